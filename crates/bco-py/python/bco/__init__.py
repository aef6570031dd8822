"""bco: behavioral cloning from observation (BCO*, Robertson & Walter, CoRL 2020) and its
baselines, with a Rust core.

``import bco`` registers bco's environments with Gymnasium as ``bco/ID``. Then:

- environments: ``gymnasium.make("bco/MountainCar-v0")``, [`make_vec()`][bco.make_vec]
  (Gymnasium's three autoreset modes), [`bco.sb3.make_vec_env()`][bco.sb3.make_vec_env] (a
  Stable-Baselines3 ``VecEnv`` stepped in Rust; ``import bco.sb3``, which needs
  stable-baselines3);
- demonstrations: [`collect()`][bco.collect] (from an expert or an epsilon-expert),
  [`Demonstrations`][bco.Demonstrations] (Minari folders and objects, NumPy episodes);
- learners: [`train()`][bco.train.train] (BC, BCO, BCO*, GAIL, GAIfO, Value-DICE, PPO), giving a
  [`Run`][bco.Run];
- policies: [`Policy`][bco.Policy] with Stable-Baselines3's ``predict``.
"""

import os as _os

import gymnasium as _gym

from _bco_cli import MODELS_REMEDY as _MODELS_REMEDY
from _bco_cli import unsupported as _unsupported

try:
    from bco import _bco
except ImportError as _e:
    # A copied site-packages, or a wheel forced onto another machine: say what the wheel needs,
    # not only what the loader missed.
    raise ImportError(_unsupported(_e)) from _e

# The MuJoCo envs read Gymnasium 1.4's model XMLs from the installed gymnasium
# ($BCO_MUJOCO_MODELS still wins).
_bco.set_models_dir(
    _os.path.join(_os.path.dirname(_gym.__file__), "envs", "mujoco", "assets"),
    _MODELS_REMEDY,
)

from bco.demonstrations import Demonstrations, Episode, collect  # noqa: E402
from bco.envs import BcoEnv, BcoVectorEnv, env_ids, make_vec  # noqa: E402
from bco.policy import Policy  # noqa: E402
from bco.train import Run, algorithms, evaluate, train  # noqa: E402
from bco.envs import _register  # noqa: E402

_register()

__version__ = _bco.__version__

__all__ = [
    "BcoEnv",
    "BcoVectorEnv",
    "Demonstrations",
    "Episode",
    "Policy",
    "Run",
    "algorithms",
    "collect",
    "env_ids",
    "evaluate",
    "make_vec",
    "train",
]
