"""A task that ships nowhere else: a 2-D point mass that must reach a goal, as a user's own
Gymnasium environment (bco trains on envs it does not have built in).

Importing this module registers, with Gymnasium:

- ``PointMass-v0``: observation Box(-1, 1, (4,), float32) = (x, y, gx, gy), the position and
  the goal; action Box(-1, 1, (2,), float32), a velocity; next position
  ``clip(pos + speed * clip(action, -1, 1), -1, 1)``; reward ``-|pos - goal|`` (Euclidean,
  after the step). An episode never terminates: it is truncated after 50 steps (the
  registered time limit), so every episode has 50 steps and the returns compare directly.
  ``reset(seed=...)`` draws position and goal uniformly in [-1, 1]^2 from ``self.np_random``.
  The keyword ``speed`` (0.1) scales the moves: ``gym.make("PointMass-v0", speed=0.2)`` is
  another env (to test that a run records its env's kwargs).
- ``PointMassDiscrete-v0``: the same with Discrete(5) actions: stay, +x, -x, +y, -y, each a
  move of ``speed``.
- ``ExplodingPointMass-v0``: PointMass whose ``step`` raises ``RuntimeError("boom at episode
  7")`` during its 7th episode (counted per env instance, from its resets), but only while
  :data:`EXPLODE` is true (initially: unless ``$POINT_MASS_EXPLODE`` is ``0``), so that the
  run it broke can be resumed without the fault.
- ``Constant-v0``: a trivial env for benchmarks: the same observation (zeros, (4,)) every step,
  action Box(-1, 1, (2,)), reward 0, never terminates; 1000 steps an episode.

:func:`expert_action` is a scripted expert (straight to the goal) and :func:`record_demos`
records its episodes with Minari's ``DataCollector``.
"""

from __future__ import annotations

import os
import warnings
from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = [
    "PointMass",
    "PointMassDiscrete",
    "ExplodingPointMass",
    "ConstantEnv",
    "expert_action",
    "record_demos",
    "EXPLODE",
    "MAX_EPISODE_STEPS",
]

#: The registered time limit of the point-mass envs.
MAX_EPISODE_STEPS = 50

#: The speed of the point mass: the distance of a full-throttle move.
SPEED = 0.1

#: Whether ExplodingPointMass raises (read at every step; tests switch it off to resume).
EXPLODE = os.environ.get("POINT_MASS_EXPLODE", "1") != "0"

#: The episode (1-based, per env instance) during which ExplodingPointMass raises.
EXPLODE_AT_EPISODE = 7

# Discrete actions: stay, +x, -x, +y, -y.
_MOVES = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


class PointMass(gym.Env):
    """A point mass in [-1, 1]^2 that must reach a goal; see the module's docstring."""

    metadata = {"render_modes": []}

    def __init__(self, speed: float = SPEED, render_mode: Optional[str] = None) -> None:
        if not (np.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a positive number, not {speed!r}")
        self.speed = float(speed)
        self.render_mode = render_mode
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.action_space = self._action_space()
        self._pos = np.zeros(2)
        self._goal = np.zeros(2)

    def _action_space(self) -> gym.Space:
        return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def _velocity(self, action: Any) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"PointMass takes an action of shape (2,), not {np.shape(action)}")
        return np.clip(a, -1.0, 1.0)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self._pos, self._goal]).astype(np.float32)

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict] = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._pos = self.np_random.uniform(-1.0, 1.0, size=2)
        self._goal = self.np_random.uniform(-1.0, 1.0, size=2)
        return self._obs(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        self._pos = np.clip(self._pos + self.speed * self._velocity(action), -1.0, 1.0)
        reward = -float(np.linalg.norm(self._pos - self._goal))
        return self._obs(), reward, False, False, {}


class PointMassDiscrete(PointMass):
    """PointMass with Discrete(5) actions: stay, +x, -x, +y, -y (each a move of ``speed``)."""

    def _action_space(self) -> gym.Space:
        return spaces.Discrete(5)

    def _velocity(self, action: Any) -> np.ndarray:
        a = np.asarray(action)
        k = int(a.reshape(-1)[0]) if a.size == 1 and np.issubdtype(a.dtype, np.integer) else -1
        if not 0 <= k < 5:
            raise ValueError(f"PointMassDiscrete takes an action in Discrete(5), not {action!r}")
        return _MOVES[k]


EPISODES = 0
"""Episodes of ExplodingPointMass started in this process, over all its instances (bco makes
an env per rollout worker and task, so an instance's own count says little)."""


class ExplodingPointMass(PointMass):
    """PointMass whose ``step`` raises ``RuntimeError("boom at episode 7")`` in the 7th
    episode this process runs of it (:data:`EPISODES`) while :data:`EXPLODE` is true."""

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict] = None
    ) -> tuple[np.ndarray, dict]:
        global EPISODES
        EPISODES += 1
        self.episode = EPISODES
        return super().reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        if EXPLODE and self.episode == EXPLODE_AT_EPISODE:
            raise RuntimeError(f"boom at episode {EXPLODE_AT_EPISODE}")
        return super().step(action)


class ConstantEnv(gym.Env):
    """The cheapest env: the same observation every step, reward 0, never terminates."""

    metadata = {"render_modes": []}

    def __init__(self, render_mode: Optional[str] = None) -> None:
        self.render_mode = render_mode
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._obs = np.zeros(4, dtype=np.float32)

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict] = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return self._obs.copy(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        # A fresh array each step: Gymnasium's checker refuses data shared between calls.
        return self._obs.copy(), 0.0, False, False, {}


class LayoutEnv(gym.Env):
    """Observations of shape (2, 3), the values ``arange(6) + t`` in C order at step ``t``,
    handed out Fortran-ordered: bco must read them in C order, as ``numpy.ravel`` does."""

    metadata = {"render_modes": []}

    def __init__(self, dtype: Any = np.float32, render_mode: Optional[str] = None) -> None:
        self.render_mode = render_mode
        self.dtype = np.dtype(dtype)
        self.observation_space = spaces.Box(-100.0, 100.0, shape=(2, 3), dtype=self.dtype)
        self.action_space = spaces.Discrete(2)
        self._t = 0

    def _obs(self) -> np.ndarray:
        values = np.arange(6, dtype=self.dtype).reshape(2, 3) + self._t
        return np.asfortranarray(values)

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict] = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._t = 0
        return self._obs(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        self._t += 1
        return self._obs(), 0.0, False, False, {}


def expert_action(obs: np.ndarray, discrete: bool = False, speed: float = SPEED) -> Any:
    """The scripted expert: straight toward the goal.

    Continuous: ``clip((goal - pos) / speed, -1, 1)`` (float32, shape (2,)), which lands on the
    goal and stays. Discrete: along the axis with the larger gap (stay once both gaps are
    under half a move)."""
    obs = np.asarray(obs, dtype=np.float64)
    gap = obs[2:4] - obs[0:2]
    if not discrete:
        return np.clip(gap / speed, -1.0, 1.0).astype(np.float32)
    if np.abs(gap).max() < speed / 2:
        return 0
    if abs(gap[0]) >= abs(gap[1]):
        return 1 if gap[0] > 0 else 2
    return 3 if gap[1] > 0 else 4


def record_demos(
    env_id: str, n_episodes: int, seed: int, dataset_id: str, **kwargs: Any
) -> Any:
    """``n_episodes`` episodes of :func:`expert_action` on ``gym.make(env_id, **kwargs)``,
    recorded by Minari's ``DataCollector`` (episode ``i`` reset with seed ``seed + i``), as
    the ``minari.MinariDataset`` ``dataset_id`` (e.g. ``"pointmass/expert-v0"``, written under
    ``$MINARI_DATASETS_PATH``)."""
    import minari

    env = minari.DataCollector(gym.make(env_id, **kwargs))
    discrete = isinstance(env.action_space, spaces.Discrete)
    speed = env.unwrapped.speed
    for i in range(n_episodes):
        obs, _ = env.reset(seed=seed + i)
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(expert_action(obs, discrete, speed))
            done = terminated or truncated
    with warnings.catch_warnings():
        # Minari's advice for published datasets (a code permalink, an author email).
        warnings.filterwarnings("ignore", category=UserWarning, module="minari")
        dataset = env.create_dataset(
            dataset_id=dataset_id,
            algorithm_name="scripted-expert",
            author="bco tests",
            description=f"{n_episodes} episodes of the scripted straight-to-goal expert on {env_id}",
        )
    env.close()
    return dataset


def _register(env_id: str, entry_point: str, max_episode_steps: int) -> None:
    # Re-importing the module (importlib.reload, or as another name) must not warn.
    if env_id not in gym.registry:
        gym.register(id=env_id, entry_point=entry_point, max_episode_steps=max_episode_steps)


_register("PointMass-v0", "point_mass:PointMass", MAX_EPISODE_STEPS)
_register("PointMassDiscrete-v0", "point_mass:PointMassDiscrete", MAX_EPISODE_STEPS)
_register("ExplodingPointMass-v0", "point_mass:ExplodingPointMass", MAX_EPISODE_STEPS)
_register("Constant-v0", "point_mass:ConstantEnv", 1000)
_register("Layout-v0", "point_mass:LayoutEnv", 5)
if "Layout64-v0" not in gym.registry:
    gym.register(
        id="Layout64-v0", entry_point="point_mass:LayoutEnv", max_episode_steps=5,
        kwargs={"dtype": "float64"},
    )
