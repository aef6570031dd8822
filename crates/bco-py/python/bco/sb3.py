"""bco's environments as a Stable-Baselines3 ``VecEnv`` stepped in Rust (SB3 is an optional
dependency: ``pip install stable-baselines3``)::

    from stable_baselines3 import PPO
    import bco.sb3

    venv = bco.sb3.make_vec_env("bco/HalfCheetah-v5", n_envs=16, num_threads=2, seed=0)
    model = PPO("MlpPolicy", venv).learn(100_000)

The sub-environments step in Rust on ``num_threads`` threads
([`bco.BcoVectorEnv`][bco.BcoVectorEnv] in Gymnasium's same-step autoreset mode), and the
``VecEnv`` gives what SB3's ``DummyVecEnv`` over ``gymnasium.make("bco/ID")`` gives, step for
step: float32 rewards, ``dones``, and per sub-env info dicts with ``TimeLimit.truncated`` and,
where an episode ended, ``terminal_observation`` (the episode's last observation; the returned
one is the next episode's first) and that last step's info; ``reset_infos`` holds each reset's
info. Seeds are SB3's: ``seed(s)`` makes the next ``reset()`` seed sub-env ``i`` with ``s + i``,
once. SB3's wrappers (``VecMonitor``, ``VecNormalize``, ``VecFrameStack``, ...) stack on it.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnv, VecMonitor
    from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn
except ImportError as _e:  # pragma: no cover - exercised only without SB3
    raise ImportError(
        "bco.sb3 needs Stable-Baselines3: pip install stable-baselines3 "
        f"(import failed: {_e})"
    ) from _e

from gymnasium.vector import AutoresetMode

from bco.envs import BcoVectorEnv

__all__ = ["BcoVecEnv", "make_vec_env"]


def _env_info(infos: dict, i: int) -> dict:
    """Sub-env ``i``'s info dict from infos batched as ``SyncVectorEnv`` batches them."""
    return {
        k: v[i]
        for k, v in infos.items()
        if not k.startswith("_") and k not in ("final_obs", "final_info") and infos[f"_{k}"][i]
    }


class BcoVecEnv(VecEnv):
    """``n_envs`` copies of one of bco's environments as an SB3 ``VecEnv``, stepped in Rust
    on ``num_threads`` threads (default: all cores). See [`bco.sb3`][bco.sb3]."""

    def __init__(
        self,
        env_id: str,
        n_envs: int = 1,
        num_threads: Optional[int] = None,
        max_episode_steps: Optional[int] = None,
    ) -> None:
        self._venv = BcoVectorEnv(
            env_id,
            n_envs,
            num_threads,
            max_episode_steps,
            autoreset_mode=AutoresetMode.SAME_STEP,
        )
        self._actions: Optional[np.ndarray] = None
        super().__init__(
            n_envs, self._venv.single_observation_space, self._venv.single_action_space
        )
        self.metadata = self._venv.metadata

    def reset(self) -> np.ndarray:
        """Reset every sub-env, with the seeds and options of the last ``seed()`` and
        ``set_options()`` (used once, as SB3's ``DummyVecEnv`` uses them)."""
        seeds = list(self._seeds)
        options = [o for o in self._options if o]
        if options:
            raise ValueError(
                f"bco's environments take no reset options (got {options}): "
                "call set_options() with none"
            )
        # Unseeded sub-envs continue their streams, as Gymnasium's envs do under DummyVecEnv;
        # none seeded at the first reset: sub-env i as seeded with i (BcoVectorEnv's rule).
        obs, infos = self._venv.reset(seed=None if all(s is None for s in seeds) else seeds)
        self.reset_infos = [_env_info(infos, i) for i in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async(actions): call step(actions)")
        obs, rewards, terminated, truncated, infos = self._venv.step(self._actions)
        self._actions = None
        dones = terminated | truncated
        final_info = infos.get("final_info", {})
        final_obs = infos.get("final_obs")
        out: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            if dones[i]:
                info = _env_info(final_info, i)
                self.reset_infos[i] = _env_info(infos, i)
            else:
                info = _env_info(infos, i)
            info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            if dones[i]:
                info["terminal_observation"] = final_obs[i]
            out.append(info)
        return obs, rewards.astype(np.float32), dones, out

    def close(self) -> None:
        self._venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The vector env's attribute (``render_mode``, ``spec``, ...), once per sub-env: the
        sub-envs are alike."""
        return [getattr(self._venv, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(
            f"cannot set {attr_name!r}: bco's sub-envs are Rust objects without Python "
            "attributes; use DummyVecEnv over gymnasium.make(\"bco/ID\") for that"
        )

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        raise AttributeError(
            f"cannot call {method_name!r}: bco's sub-envs are Rust objects without Python "
            "methods; use DummyVecEnv over gymnasium.make(\"bco/ID\") for that"
        )

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """No sub-env is wrapped (a ``VecMonitor`` stacks on the ``VecEnv`` instead)."""
        return [False] * len(self._get_indices(indices))

    def get_images(self) -> Sequence[Optional[np.ndarray]]:
        return [None] * self.num_envs


def make_vec_env(
    env_id: str,
    n_envs: int = 1,
    seed: Optional[int] = None,
    num_threads: Optional[int] = None,
    max_episode_steps: Optional[int] = None,
    monitor: bool = True,
) -> VecEnv:
    """SB3's ``make_vec_env`` for bco's environments, stepped in Rust: a
    [`BcoVecEnv`][bco.sb3.BcoVecEnv] of ``n_envs`` copies of ``env_id`` (``bco/ID`` or ``ID``),
    seeded as SB3's ``make_vec_env`` seeds (``seed(seed)``: a random seed when ``None``, used at
    the first ``reset()``), inside a ``VecMonitor`` (``monitor``: episode returns and lengths in
    ``info["episode"]``, as the ``Monitor`` SB3 puts around each env)."""
    venv = BcoVecEnv(env_id, n_envs, num_threads, max_episode_steps)
    if seed is not None:
        venv.action_space.seed(seed)
    venv.seed(seed)
    return VecMonitor(venv) if monitor else venv
