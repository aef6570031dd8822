"""bco's environments as Gymnasium environments: ``BcoEnv`` (a ``gymnasium.Env``) and
``BcoVectorEnv`` (a ``gymnasium.vector.VectorEnv`` that steps its sub-environments in Rust).

Importing [`bco`][bco] registers every environment of ``bco envs`` as ``bco/ID``::

    env = gymnasium.make("bco/CartPole-v1")          # Gymnasium's TimeLimit and checkers
    venv = gymnasium.make_vec("bco/HalfCheetah-v5", num_envs=16)
    venv = bco.make_vec("bco/HalfCheetah-v5", num_envs=16, num_threads=2)

They are Gymnasium-exact: from the same physical state, with the same actions, they give
Gymnasium's observations (float32), rewards and flags. Two differences: their random starts
draw from bco's own generator (ChaCha8), so ``reset(seed=s)`` starts elsewhere than
Gymnasium's env with the same seed; and an env never seeded behaves as if seeded with 0
(sub-environment ``i`` of a vector env: with ``i``), so that runs are reproducible.
"""

from __future__ import annotations

import functools
import importlib.util
from typing import Any, Callable, Optional, Sequence, Union

import numpy as np
import gymnasium as gym
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from bco import _bco, render

__all__ = ["BcoEnv", "BcoVectorEnv", "make_vec", "env_ids", "learner_env", "NAMESPACE"]

#: The Gymnasium namespace of bco's environments.
NAMESPACE = "bco"


def _space(d: dict, dtype: Any = np.float32) -> gym.Space:
    if d["type"] == "Discrete":
        return spaces.Discrete(d["n"])
    shape = tuple(d["shape"])
    return spaces.Box(
        low=np.asarray(d["low"], dtype=np.float32).reshape(shape).astype(dtype),
        high=np.asarray(d["high"], dtype=np.float32).reshape(shape).astype(dtype),
        shape=shape,
        dtype=dtype,
    )


def _obs_dtype(dtype: Any) -> str:
    """The name of an observation dtype (``np.float32``, ``"float64"``, ...)."""
    try:
        return np.dtype(dtype).name
    except TypeError:
        raise ValueError(f"dtype={dtype!r}: give np.float32 or np.float64") from None


def _bare_id(env_id: str) -> str:
    """``bco/CartPole-v1`` or ``CartPole-v1`` -> ``CartPole-v1``."""
    prefix = NAMESPACE + "/"
    return env_id[len(prefix):] if env_id.startswith(prefix) else env_id


PYTHON_PREFIX = "py:"


def learner_env(env: Union[str, Callable[[], gym.Env]]) -> str:
    """The id bco's learners know ``env`` by, registering a Gymnasium env of your own with
    bco where needed.

    ``env`` is one of bco's own envs (``ID`` or ``bco/ID``: stepped in Rust), or an env of
    your own, stepped in Python through a bridge: a Gymnasium id registered in this process
    (``"MyRobot-v0"``, which becomes ``"py:MyRobot-v0"``), ``"py:MODULE:ID"`` (bco imports
    MODULE, then makes ID; what the CLI takes too), or a function of no arguments that makes
    the env (``lambda: gym.make("MyRobot-v0", difficulty=2)``: known as
    ``"py:" + env.spec.id``, with ``env.spec.kwargs`` recorded beside it in the run's config).
    An env of your own needs Box or Discrete spaces and a time limit.
    """
    if callable(env) and not isinstance(env, str):
        # One env is made, to read its spaces and spec (a spec-less env is refused there).
        env_id, _ = _bco.register_env(None, env)
        return env_id
    if not isinstance(env, str):
        raise TypeError(
            f"env must be an id or a function that makes an env, not {type(env).__name__}"
        )
    bare = _bare_id(env)
    if bare in _bco.builtin_env_ids():
        return bare
    if bare.startswith(PYTHON_PREFIX):
        gym_id = bare[len(PYTHON_PREFIX):]
    elif ":" in bare or bare in gym.registry:
        gym_id = bare
    else:
        raise ValueError(
            f"unknown environment id `{env}`: not one of bco's ({', '.join(env_ids())}) and not "
            "registered with Gymnasium in this process; import the package that registers it, "
            "or give `py:MODULE:ID`"
        )
    env_id = PYTHON_PREFIX + gym_id
    _check_gym_id(env, gym_id)
    try:
        _bco.register_env(env_id, functools.partial(gym.make, gym_id))
    except gym.error.UnregisteredEnv as e:
        # Not in Gymnasium's registry: a bad id, as an unknown id of bco's is.
        raise ValueError(f"unknown environment id `{env}`: {e}") from e
    return env_id


def _check_gym_id(env: str, gym_id: str) -> None:
    """A ValueError for an id Gymnasium cannot parse, or whose MODULE (``MODULE:ID``) does not
    exist, rather than Gymnasium's own error types."""
    module, _, name = gym_id.rpartition(":")
    try:
        gym.envs.registration.parse_env_id(name)
    except gym.error.Error as e:
        raise ValueError(f"environment id `{env}`: {e}") from None
    if module:
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            raise ValueError(
                f"environment id `{env}`: there is no module {module!r} to import (the MODULE "
                "of py:MODULE:ID; is it on sys.path?)"
            )


def _check_seed(seed: Optional[int]) -> Optional[int]:
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int or None, not {seed!r}")
    return int(seed)


def _check_render_mode(render_mode: Optional[str]) -> None:
    if render_mode is not None:
        raise ValueError(
            f"bco's vector env does not render (render_mode={render_mode!r}): render one env "
            "(gymnasium.make(\"bco/ID\", render_mode=...)), or a vector of them with "
            "gymnasium.make_vec(\"bco/ID\", vectorization_mode=\"sync\", render_mode=...)"
        )


def _check_options(options: Optional[dict]) -> None:
    if options:
        raise ValueError(
            f"bco's environments take no reset options (got {sorted(options)}); "
            "to start from a given state use env.unwrapped.state = ... (classic control) "
            "or env.unwrapped.set_state(qpos, qvel) (MuJoCo)"
        )


class BcoEnv(gym.Env):
    """One of bco's environments, stepped in Rust.

    Made by ``gymnasium.make("bco/ID")``, which adds the registered time limit; made
    directly (``BcoEnv("CartPole-v1")``) it has none unless ``max_episode_steps`` is given.

    Classic-control envs expose Gymnasium's ``unwrapped.state`` (a float64 array, settable);
    MuJoCo envs ``set_state(qpos, qvel)``, ``qpos``, ``qvel`` and ``state_vector()``.

    ``dtype`` is the observations': ``np.float32`` (the default: what bco's learners and
    datasets take) or, for the MuJoCo envs, ``np.float64``, Gymnasium's own observations
    bit for bit (``gymnasium.make("bco/HalfCheetah-v5", dtype=np.float64)``).

    ``render_mode`` is one of Gymnasium's env of the same id (``metadata["render_modes"]``:
    ``"human"``, ``"rgb_array"``; MuJoCo also ``"depth_array"``, ``"rgbd_tuple"``): frames
    are drawn by that env with this env's exact state copied into it (``bco.render``).
    The MuJoCo envs also take Gymnasium's render options (``width``, ``height``,
    ``camera_id``, ``camera_name``, ``default_camera_config``, ``max_geom``,
    ``visual_options``), which go to that env only; any other keyword is a ``TypeError``, as
    in Gymnasium.
    """

    # Every mode of some env, for gymnasium.make; each env's own metadata is its id's.
    metadata = {"render_modes": render.RENDER_MODES}

    def __init__(
        self,
        env_id: str,
        render_mode: Optional[str] = None,
        max_episode_steps: Optional[int] = None,
        dtype: Any = np.float32,
        **render_options: Any,
    ) -> None:
        self.env_id = _bare_id(env_id)
        # Before the core: a keyword bco does not take is refused before anything is made.
        render_options = render.check_render_options(self.env_id, render_options)
        self._core = _bco.EnvCore(self.env_id, max_episode_steps, _obs_dtype(dtype))
        self.observation_space = _space(self._core.observation_space, self._core.dtype)
        self.action_space = _space(self._core.action_space)
        self.metadata = render.metadata(self.env_id)
        render.check_render_mode(self.env_id, render_mode)
        self.render_mode = render_mode
        self._renderer = (
            None if render_mode is None
            else render.Renderer(
                self.env_id, render_mode, self._core.get_state, render_options
            )
        )

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict] = None
    ) -> tuple[np.ndarray, dict]:
        seed = _check_seed(seed)
        super().reset(seed=seed)
        _check_options(options)
        obs = self._core.reset(seed)
        if self._renderer is not None:
            self._renderer.reset()
        return obs, self._core.info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        out = self._core.step(action)
        if self._renderer is not None:
            self._renderer.stepped(action)
        return out

    def render(self) -> Any:
        """Gymnasium's frame of this env's state in ``render_mode`` (``"rgb_array"``: an
        ``(H, W, 3)`` uint8 array; ``"human"``: drawn in a window, ``None``). The first frame
        starts the renderer; where it cannot start, a ``RuntimeError`` says what to install."""
        if self._renderer is None:
            gym.logger.warn(
                f"{self.env_id}: render() without a render_mode draws nothing: give one, "
                f'e.g. gymnasium.make("bco/{self.env_id}", render_mode="rgb_array")'
            )
            return None
        return self._renderer.render()

    def close(self) -> None:
        """Close the renderer's window or GL context, if one was started."""
        if self._renderer is not None:
            self._renderer.close()

    def _physical(self, key: str) -> np.ndarray:
        state = self._core.get_state()
        if key not in state:
            kind = "MuJoCo" if "qpos" in state else "classic-control"
            raise AttributeError(f"{self.env_id} is a {kind} env: it has no {key}")
        return state[key]

    @property
    def state(self) -> np.ndarray:
        """The exact physical state of a classic-control env (float64), as Gymnasium's."""
        return self._physical("state")

    @state.setter
    def state(self, value: Sequence[float]) -> None:
        self._physical("state")
        self._core.set_state([float(x) for x in np.asarray(value, dtype=np.float64).ravel()])

    @property
    def qpos(self) -> np.ndarray:
        """A MuJoCo env's joint positions (a copy)."""
        return self._physical("qpos")

    @property
    def qvel(self) -> np.ndarray:
        """A MuJoCo env's joint velocities (a copy)."""
        return self._physical("qvel")

    def state_vector(self) -> np.ndarray:
        """``concatenate([qpos, qvel])``, as Gymnasium's MuJoCo envs."""
        return np.concatenate([self.qpos, self.qvel])

    def set_state(self, qpos: Sequence[float], qvel: Sequence[float]) -> np.ndarray:
        """Put a MuJoCo env in the state ``(qpos, qvel)``; returns the observation there."""
        self._physical("qpos")
        obs = self._core.set_state(
            [float(x) for x in np.asarray(qpos, dtype=np.float64).ravel()],
            [float(x) for x in np.asarray(qvel, dtype=np.float64).ravel()],
        )
        if self._renderer is not None:
            self._renderer.state_set()
        return obs


class BcoVectorEnv(VectorEnv):
    """``num_envs`` copies of one of bco's environments, stepped in Rust.

    Steps release the GIL; MuJoCo envs step on ``num_threads`` threads (default: all cores).
    ``autoreset_mode`` is one of Gymnasium 1.x's, and behaves as ``SyncVectorEnv``'s:

    - ``AutoresetMode.NEXT_STEP`` (the default): after a sub-env's episode ends, its next
      ``step`` resets it, ignores its action, and returns the first observation with reward 0
      and both flags false;
    - ``AutoresetMode.SAME_STEP``: the step that ends an episode resets the sub-env and
      returns the first observation of the next one; the last observation and info are in
      ``infos["final_obs"]`` and ``infos["final_info"]`` (masks ``_final_obs``,
      ``_final_info``);
    - ``AutoresetMode.DISABLED``: a sub-env whose episode ended must be reset with
      ``reset(options={"reset_mask": mask})`` before its next step.

    ``reset(options={"reset_mask": mask})`` (a bool array, one per sub-env) resets only those
    sub-envs, in any mode. ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i``, as
    ``SyncVectorEnv`` does. Infos are batched as ``SyncVectorEnv`` batches them: an array per
    key and a ``_key`` mask of the sub-envs that gave it. Each step returns new arrays,
    written in place by the sub-envs.

    With ``gymnasium.make_vec``, the mode is a keyword argument:
    ``gymnasium.make_vec("bco/ID", num_envs=8, autoreset_mode=AutoresetMode.SAME_STEP)``
    (Gymnasium passes ``vector_kwargs`` only to its own vector envs: with
    ``vectorization_mode="sync"`` those give ``SyncVectorEnv`` over [`BcoEnv`][bco.BcoEnv]).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        env_id: str,
        num_envs: int = 1,
        num_threads: Optional[int] = None,
        max_episode_steps: Optional[int] = None,
        render_mode: Optional[str] = None,
        autoreset_mode: Union[AutoresetMode, str] = AutoresetMode.NEXT_STEP,
        dtype: Any = np.float32,
    ) -> None:
        _check_render_mode(render_mode)
        if _obs_dtype(dtype) != "float32":
            raise ValueError(
                f"bco's vector env gives float32 observations (dtype={dtype!r}): for "
                "Gymnasium's float64 ones, vectorize the single env: gymnasium.make_vec"
                '("bco/ID", vectorization_mode="sync", dtype=np.float64)'
            )
        self.env_id = _bare_id(env_id)
        mode = _autoreset_mode(autoreset_mode)
        self._core = _bco.VecEnvCore(
            self.env_id, num_envs, num_threads, max_episode_steps, mode.value
        )
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.autoreset_mode = mode
        self.num_envs = num_envs
        self.single_observation_space = _space(self._core.observation_space)
        self.single_action_space = _space(self._core.action_space)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        self._seeded = False

    def reset(
        self,
        *,
        seed: Optional[Union[int, Sequence[Optional[int]]]] = None,
        options: Optional[dict] = None,
    ) -> tuple[np.ndarray, dict]:
        mask = None
        if options and "reset_mask" in options:
            mask = _check_reset_mask(options["reset_mask"], self.num_envs)
            options = {k: v for k, v in options.items() if k != "reset_mask"}
        _check_options(options)
        if seed is None:
            seeds = [None] * self.num_envs if self._seeded else list(range(self.num_envs))
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [_check_seed(seed + i) for i in range(self.num_envs)]
        else:
            seeds = [_check_seed(s) for s in seed]
        if len(seeds) != self.num_envs:
            raise ValueError(f"{len(seeds)} seeds for {self.num_envs} envs: give one per env")
        if seed is not None:
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(
                next((s for s in seeds if s is not None), None)
            )
        self._seeded = True
        return self._core.reset(seeds, mask)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        return self._core.step(actions)


def _autoreset_mode(mode: Union[AutoresetMode, str]) -> AutoresetMode:
    """An ``AutoresetMode``, from one or its value (``"NextStep"``, ``"SameStep"``,
    ``"Disabled"``)."""
    try:
        return AutoresetMode(mode)
    except ValueError:
        raise ValueError(
            f"autoreset_mode={mode!r}: give a gymnasium.vector.AutoresetMode "
            f"({', '.join(m.name for m in AutoresetMode)}) or its value "
            f"({', '.join(repr(m.value) for m in AutoresetMode)})"
        ) from None


def _check_reset_mask(mask: Any, num_envs: int) -> list[bool]:
    """``options["reset_mask"]``, checked as ``SyncVectorEnv`` checks it."""
    if not isinstance(mask, np.ndarray):
        raise TypeError(
            f"options['reset_mask'] must be a numpy array of {num_envs} bools, "
            f"not {type(mask).__name__}"
        )
    if mask.shape != (num_envs,):
        raise ValueError(
            f"options['reset_mask'] must have shape ({num_envs},), one per sub-env, "
            f"not {mask.shape}"
        )
    if mask.dtype != np.bool_:
        raise TypeError(f"options['reset_mask'] must have dtype bool, not {mask.dtype}")
    if not mask.any():
        raise ValueError("options['reset_mask'] resets nothing: set at least one value True")
    return [bool(m) for m in mask]


def make_vec(
    env_id: str,
    num_envs: int = 1,
    num_threads: Optional[int] = None,
    max_episode_steps: Optional[int] = None,
    autoreset_mode: Union[AutoresetMode, str] = AutoresetMode.NEXT_STEP,
) -> BcoVectorEnv:
    """A vector env of ``num_envs`` copies of ``env_id`` (``bco/ID`` or ``ID``), stepped in
    Rust on ``num_threads`` threads (default: all cores), with Gymnasium's ``autoreset_mode``
    (see [`BcoVectorEnv`][bco.BcoVectorEnv])."""
    return BcoVectorEnv(
        env_id, num_envs, num_threads, max_episode_steps, autoreset_mode=autoreset_mode
    )


def env_ids() -> list[str]:
    """The ids of bco's environments, without the ``bco/`` prefix."""
    return [s["id"] for s in _bco.env_specs()]


def _register() -> None:
    """Register every env as ``bco/ID`` (once per process)."""
    for s in _bco.env_specs():
        gym_id = f"{NAMESPACE}/{s['id']}"
        if gym_id in gym.registry:
            continue
        gym.register(
            id=gym_id,
            entry_point="bco.envs:BcoEnv",
            vector_entry_point="bco.envs:BcoVectorEnv",
            kwargs={"env_id": s["id"]},
            max_episode_steps=s["max_episode_steps"],
            reward_threshold=s["reward_threshold"],
        )
