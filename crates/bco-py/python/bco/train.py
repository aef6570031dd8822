"""Learners: [`train()`][bco.train.train] runs what ``bco train`` runs, in the same run
directory."""

from __future__ import annotations

import csv
import json
import math
import operator
import os
import warnings
from pathlib import Path
from typing import Any, Callable, Optional, Union

from bco import _bco
from bco.demonstrations import Demonstrations
from bco.policy import Policy

__all__ = ["train", "evaluate", "Run", "algorithms"]

PathLike = Union[str, "os.PathLike[str]"]


def algorithms() -> list[str]:
    """The learners ``train`` takes (``bco train --algo``)."""
    return list(_bco.algorithms())


def _number(text: str) -> Any:
    if text == "":
        return None
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


class Run:
    """A run directory: ``config.toml``, ``progress.csv``, ``summary.json``, ``policy.safetensors``,
    ``checkpoints/``."""

    def __init__(self, path: PathLike) -> None:
        self.path = Path(path)
        if not (self.path / "config.toml").is_file():
            raise FileNotFoundError(f"{self.path} holds no config.toml: not a bco run directory")

    @property
    def config(self) -> dict:
        """The resolved config (every default written out), as ``config.toml`` has it."""
        return json.loads(_bco.read_config(str(self.path / "config.toml")))

    @property
    def progress(self) -> list[dict]:
        """The rows of ``progress.csv``, one per iteration, numbers as numbers."""
        with open(self.path / "progress.csv", newline="") as f:
            return [{k: _number(v) for k, v in row.items()} for row in csv.DictReader(f)]

    @property
    def summary(self) -> dict:
        """``summary.json``: the final and best normalized reward, the constants, timings."""
        with open(self.path / "summary.json") as f:
            return json.load(f)

    @property
    def normalized_reward(self) -> float:
        """The last iteration's normalized reward."""
        return float(self.progress[-1]["normalized_reward"])

    @property
    def policy(self) -> Policy:
        """The final policy, ``policy.safetensors``."""
        return Policy.load(self.path / "policy.safetensors")

    @property
    def best_policy(self) -> Policy:
        """The best evaluated policy, ``policy_best.safetensors``."""
        return Policy.load(self.path / "policy_best.safetensors")

    def __repr__(self) -> str:
        return f"Run({str(self.path)!r})"


def evaluate(
    env: Union[str, Callable[[], Any]],
    policy: str = "random",
    episodes: int = 100,
    seed: int = 0,
    *,
    epsilon: Optional[float] = None,
    noise_variance: Optional[float] = None,
    threads: Optional[int] = None,
) -> dict:
    """What ``bco eval --policy NAME`` measures: the returns of a named policy (``random``, or
    ``scripted`` where bco has one), an epsilon-expert with ``epsilon`` (discrete) or Gaussian
    ``noise_variance`` (continuous), over ``episodes`` seeded episodes of ``env`` (any env
    [`train()`][bco.train.train] takes). Returns ``episodes``, ``mean``, ``std``, ``min``, ``max``,
    ``steps``.
    """
    from bco.envs import learner_env

    keys = ("episodes", "mean", "std", "min", "max", "steps")
    values = _bco.evaluate(
        learner_env(env),
        policy,
        _count("episodes", episodes, optional=False),
        _count("seed", seed, optional=False),
        _count("threads", threads),
        epsilon,
        noise_variance,
    )
    return dict(zip(keys, values))


def _count(name: str, value: Any, optional: bool = True) -> Optional[int]:
    """``value`` as the whole number a keyword takes: a TypeError for another type (a bool
    too), a ValueError for a negative one or one past 64 bits, rather than the
    OverflowError of the conversion to Rust."""
    if value is None and optional:
        return None
    if isinstance(value, bool):
        raise TypeError(f"{name} must be an int, not a bool")
    try:
        n = operator.index(value)
    except TypeError:
        raise TypeError(
            f"{name} must be an int{' or None' if optional else ''}, not "
            f"{type(value).__name__}"
        ) from None
    if not 0 <= n < 2**64:
        raise ValueError(f"{name} = {n}: give a whole number from 0 (below 2**64)")
    return n


def _text(name: str, value: Any) -> Optional[str]:
    """``value`` as the optional string a keyword takes: a TypeError naming the keyword for
    another type, rather than the conversion's message."""
    if value is None or isinstance(value, str):
        return value
    raise TypeError(f"{name} must be a str or None, not {type(value).__name__}")


def _non_finite_key(value: Any, prefix: str = "") -> Optional[str]:
    """The dotted key of the first NaN or infinity in ``value``, if any."""
    if isinstance(value, dict):
        for k, v in value.items():
            found = _non_finite_key(v, f"{prefix}{k}.")
            if found:
                return found
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            found = _non_finite_key(v, f"{prefix}{i}.")
            if found:
                return found
    elif isinstance(value, float) and not math.isfinite(value):
        return f"{prefix[:-1]} = {value}"
    return None


def _config_json(config: dict) -> str:
    """``config`` as the JSON the learner reads; a NaN or infinity (no key of any learner takes
    one, and JSON has none) is a ValueError naming its key."""
    if not isinstance(config, dict):
        raise TypeError(
            f"config must be a dict of a config file's sections, not {type(config).__name__}"
        )
    bad = _non_finite_key(config)
    if bad is not None:
        raise ValueError(f"config key {bad}: give a finite number")
    return json.dumps(config)


def train(
    algo: str,
    env: Union[str, Callable[[], Any]],
    demos: Union[PathLike, Demonstrations],
    labeled: int = 1,
    seed: int = 0,
    out: Optional[PathLike] = None,
    config: Optional[dict] = None,
    *,
    demonstrations: Optional[int] = None,
    expert: str = "demos",
    expert_epsilon: Optional[float] = None,
    eval_episodes: Optional[int] = None,
    steps: Optional[int] = None,
    max_iterations: Optional[int] = None,
    threads: Optional[int] = None,
    tensorboard: bool = True,
    verbose: int = 1,
) -> Run:
    """Run (or resume) one experiment, as ``bco train`` does, and return its run directory.

    ``algo``: one of [`algorithms()`][bco.algorithms] (``bc``, ``bco``, ``bco-star``, ``gail``,
    ``gaifo``, ``value-dice``, ``ppo``). ``env``: one of bco's envs (``ID`` or ``bco/ID``), or a
    Gymnasium env of your own: its id registered in this process, ``"py:MODULE:ID"``, or a
    function that makes it (see [`bco.envs.learner_env()`][bco.envs.learner_env]); a Python
    exception raised in your env reaches you as itself, and the run resumes from its last
    finished iteration. ``demos``: a Minari dataset folder or
    [`Demonstrations`][bco.Demonstrations] (in-memory ones are saved once under bco's cache,
    named by their content). ``labeled``: K, the demonstrations that keep their actions (D0).
    ``out``: the run directory (default ``runs/<algo>-<env>-seed<seed>``); calling again with
    the same arguments resumes it, a different config there is refused. ``config``: sections
    and keys of a ``bco run`` TOML file, merged over the defaults, e.g.
    ``{"bco_star": {"max_iterations": 5}}``; a key the learner does not take is a KeyError.
    The keyword arguments are ``bco train``'s flags. ``tensorboard``: write TensorBoard event
    files into the run directory's ``tb/`` as the run goes (``tensorboard --logdir runs``
    shows them; off: ``False``, as ``--no-tensorboard``). ``verbose``: 0 silent, 1 a line per
    iteration on stderr, 2 also each phase.

    Training runs in Rust with the GIL released; Ctrl-C stops it within about a second with
    KeyboardInterrupt, and the run resumes from its last finished iteration.
    """
    from bco.envs import learner_env

    if isinstance(demos, Demonstrations):
        demos_path = demos._on_disk()
    else:
        demos_path = Path(demos)
    env = learner_env(env)
    if out is None:
        name = env.rsplit(":", 1)[-1]
        out = Path("runs") / f"{algo}-{name}-seed{seed}"
    path, note, _ = _bco.train(
        algo,
        env,
        str(demos_path),
        str(out),
        _count("labeled", labeled, optional=False),
        _count("seed", seed, optional=False),
        None if config is None else _config_json(config),
        demonstrations=_count("demonstrations", demonstrations),
        expert=expert,
        expert_epsilon=expert_epsilon,
        eval_episodes=_count("eval_episodes", eval_episodes),
        steps=_count("steps", steps),
        max_iterations=_count("max_iterations", max_iterations),
        threads=_count("threads", threads),
        tensorboard=bool(tensorboard),
        verbose=verbose,
    )
    if note:
        warnings.warn(note, stacklevel=2)
    return Run(path)
