"""Trained policies: a network file's actions, with Stable-Baselines3's ``predict``."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np

from bco import _bco

__all__ = ["Policy"]


class Policy:
    """A policy network file: a learner's or an expert's ``policy.safetensors``. Forward passes
    run in Rust."""

    def __init__(self, core: "_bco.PolicyCore", path: Path) -> None:
        self._core = core
        self.path = path
        self.metadata: dict = json.loads(core.metadata)
        """The file's metadata: env id, spaces, standardizer, training config."""

    @classmethod
    def load(cls, path: Union[str, "os.PathLike[str]"], seed: int = 0) -> "Policy":
        """Load a policy file; ``seed`` starts the generator of stochastic actions."""
        return cls(_bco.PolicyCore.load(str(path), seed), Path(path))

    @property
    def env_id(self) -> Optional[str]:
        """The env it was trained on."""
        return self.metadata.get("env_id")

    def seed(self, seed: int) -> None:
        """Restart the generator of stochastic actions."""
        self._core.seed(seed)

    def predict(
        self,
        observation: Any,
        state: Optional[Any] = None,
        episode_start: Optional[np.ndarray] = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, None]:
        """Stable-Baselines3's ``predict``: the action for one observation ``(obs_dim,)``, or
        for a batch ``(n, obs_dim)``; ``(actions, None)`` (these policies have no recurrent
        state). ``deterministic``: the argmax or the mean; else a draw from the policy's
        distribution (softmax over discrete actions, SAC's squashed Gaussian; a regression
        head such as BC's on a Box has nothing to draw and gives its output)."""
        obs = np.asarray(observation, dtype=np.float32)
        if obs.ndim == 1:
            return self._core.predict(obs[None, :], deterministic).squeeze(axis=0), None
        if obs.ndim != 2:
            raise ValueError(
                f"observations of shape {obs.shape}: give one (obs_dim,) or a batch (n, obs_dim)"
            )
        return self._core.predict(obs, deterministic), None

    def __repr__(self) -> str:
        return f"Policy({str(self.path)!r}, env_id={self.env_id!r}, head={self._core.head!r})"
