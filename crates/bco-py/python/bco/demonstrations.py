"""Demonstration datasets: Minari folders (the files ``bco demos`` reads and writes), Minari
dataset objects, or NumPy arrays of a user's own logs."""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Optional, Sequence, Union

import numpy as np

from bco import _bco

__all__ = ["Demonstrations", "Episode", "collect"]

PathLike = Union[str, "os.PathLike[str]"]


@dataclass(frozen=True)
class Episode:
    """One episode: ``T + 1`` observations and ``T`` of everything else, as Minari's."""

    observations: np.ndarray
    """(T + 1, obs_dim), float32 or float64 as stored
    ([`Demonstrations.observation_dtype`][bco.Demonstrations.observation_dtype])."""
    actions: Optional[np.ndarray]
    """(T,) int64 (Discrete) or (T, act_dim) float32 (Box); None for observation-only data."""
    rewards: np.ndarray
    """(T,) float64."""
    terminations: np.ndarray
    """(T,) bool."""
    truncations: np.ndarray
    """(T,) bool."""
    seed: Optional[int] = None
    """The seed of the episode's reset, where known."""

    def __len__(self) -> int:
        return len(self.rewards)


def _field(episode: Any, name: str) -> Any:
    if isinstance(episode, Mapping):
        return episode.get(name)
    return getattr(episode, name, None)


def _numbers(i: int, name: str, values: Any) -> Any:
    """``values`` (episode ``i``'s ``name``) if they are real numbers; a cast would drop a
    complex part, or read strings as numbers, in silence."""
    if values is None:
        return None
    a = np.asarray(values)
    if np.iscomplexobj(a):
        raise ValueError(f"episode {i}: {name} are complex ({a.dtype}): give real numbers")
    if a.dtype.kind not in "biuf":
        raise TypeError(f"episode {i}: {name} have dtype {a.dtype}: give numbers")
    return values


def _flags(i: int, name: str, values: Any) -> Any:
    """``values`` if they are bools (or 0 and 1), which a cast to bool would not check."""
    values = _numbers(i, name, values)
    if values is not None:
        a = np.asarray(values)
        if a.size and not np.isin(a, (0, 1)).all():
            other = a[~np.isin(a, (0, 1))].flat[0]
            raise ValueError(f"episode {i}: {name} must be bools (or 0 and 1), not {other!r}")
    return values


class Demonstrations:
    """A set of demonstrations of one environment.

    Make one with [`load()`][bco.Demonstrations.load] (a Minari dataset folder),
    [`from_minari()`][bco.Demonstrations.from_minari] (a ``minari.MinariDataset``) or
    [`from_episodes()`][bco.Demonstrations.from_episodes] (NumPy arrays); give it to
    [`bco.train()`][bco.train.train] as ``demos``.

    Observations keep their dtype: a dataset of float64 observations (every Gymnasium MuJoCo
    env's) gives float64 arrays and saves as float64. bco's learners compute in float32, and
    cast the observations as they take them.
    """

    def __init__(self, core: "_bco.DatasetCore", path: Optional[Path] = None) -> None:
        self._core = core
        self._path = path

    @classmethod
    def load(cls, path: PathLike) -> "Demonstrations":
        """A Minari dataset folder: ``path/data/main_data.hdf5`` and ``metadata.json``, as
        ``bco demos collect`` or Minari (``DataCollector``, ``create_dataset_from_buffers``)
        writes it; float32 or float64 observations."""
        path = Path(path)
        return cls(_bco.DatasetCore.load(str(path)), path)

    @classmethod
    def from_episodes(
        cls,
        env_id: Any,
        episodes: Optional[Iterable[Any]] = None,
        *,
        observations: Optional[Sequence[Any]] = None,
        actions: Optional[Sequence[Any]] = None,
        rewards: Optional[Sequence[Any]] = None,
        dataset_id: Optional[str] = None,
        algorithm_name: Optional[str] = None,
        author: Optional[str] = None,
        description: Optional[str] = None,
        observation_dtype: Any = np.float32,
    ) -> "Demonstrations":
        """Episodes of ``env_id`` (any env [`bco.train()`][bco.train.train] takes: the spaces are
        its) from arrays: each a mapping (or an object with attributes, such as Minari's
        ``EpisodeData``) with ``observations`` (T + 1, obs_dim) and optionally ``actions`` (T,)
        or (T, dim), ``rewards`` (T,), ``terminations`` and ``truncations`` (T,). Or, instead
        of ``episodes``, parallel lists: ``observations=[obs0, obs1, ...]``,
        ``actions=[act0, None, ...]`` (None: observation-only), ``rewards=[...]``. Episodes may
        differ in length. Without actions an episode is observation-only; without rewards its
        return is 0 (then normalize with ``expert="scripted"``, or give the rewards); without
        flags it ends truncated. NaN or infinity in an observation is an error naming the
        episode and step. ``observation_dtype``: ``np.float32`` (bco's envs) or
        ``np.float64`` (Gymnasium's MuJoCo envs), what the observations are kept and saved as.
        """
        return cls._from_arrays(
            env_id,
            episodes,
            observations=observations,
            actions=actions,
            rewards=rewards,
            dataset_id=dataset_id,
            algorithm_name=algorithm_name,
            author=author,
            description=description,
            observation_dtype=observation_dtype,
            from_source=False,
        )

    @classmethod
    def _from_arrays(
        cls,
        env_id: Any,
        episodes: Optional[Iterable[Any]],
        *,
        observations: Optional[Sequence[Any]],
        actions: Optional[Sequence[Any]],
        rewards: Optional[Sequence[Any]],
        dataset_id: Optional[str],
        algorithm_name: Optional[str],
        author: Optional[str],
        description: Optional[str],
        observation_dtype: Any,
        from_source: bool,
    ) -> "Demonstrations":
        """[`from_episodes()`][bco.Demonstrations.from_episodes]; ``from_source``: the arrays
        are another dataset's, whose ``dataset_id`` [`save()`][bco.Demonstrations.save] does not
        reuse."""
        from bco.envs import learner_env

        try:
            dtype = np.dtype(observation_dtype)
        except TypeError:
            # NumPy's TypeError for any name it does not know: a str is a bad value.
            kind = ValueError if isinstance(observation_dtype, str) else TypeError
            raise kind(
                f"observation_dtype {observation_dtype!r} is not a dtype: give np.float32 or "
                "np.float64"
            ) from None
        if dtype not in (np.float32, np.float64):
            raise ValueError(
                f"observation_dtype {dtype}: bco keeps observations as float32 or float64"
            )
        if observations is not None:
            if episodes is not None:
                raise ValueError("give either episodes or observations=[...], not both")
            for name, values in (("actions", actions), ("rewards", rewards)):
                if values is not None and len(values) != len(observations):
                    raise ValueError(
                        f"{len(observations)} episodes of observations but {len(values)} of "
                        f"{name}: give one entry per episode (None for none)"
                    )
            episodes = [
                {
                    "observations": obs,
                    "actions": None if actions is None else actions[i],
                    "rewards": None if rewards is None else rewards[i],
                }
                for i, obs in enumerate(observations)
            ]
        elif episodes is None:
            raise ValueError("no episodes: give episodes=[...] or observations=[...]")
        elif actions is not None or rewards is not None:
            raise ValueError("actions= and rewards= go with observations=[...], not episodes")
        arrays = []
        for i, e in enumerate(episodes):
            obs = _field(e, "observations")
            if obs is None:
                raise ValueError("every episode needs `observations`, an array (T + 1, obs_dim)")
            obs = np.asarray(_numbers(i, "observations", obs))
            if obs.ndim != 2:
                raise ValueError(
                    f"episode {i}: observations have shape {obs.shape}: give an array "
                    "(T + 1, obs_dim), one row per observation"
                )
            arrays.append(
                {
                    "observations": obs.astype(dtype, copy=False),
                    "actions": _numbers(i, "actions", _field(e, "actions")),
                    "rewards": _numbers(i, "rewards", _field(e, "rewards")),
                    "terminations": _flags(i, "terminations", _field(e, "terminations")),
                    "truncations": _flags(i, "truncations", _field(e, "truncations")),
                }
            )
        from bco.train import _text

        core = _bco.DatasetCore.from_episodes(
            learner_env(env_id),
            arrays,
            _text("dataset_id", dataset_id),
            _text("algorithm_name", algorithm_name),
            _text("author", author),
            _text("description", description),
            dtype.name,
            from_source,
        )
        return cls(core)

    @classmethod
    def from_minari(cls, dataset: Any) -> "Demonstrations":
        """A ``minari.MinariDataset`` (any of Minari's storage backends), actions and all, its
        observations in the dtype of its observation space."""
        spec = getattr(dataset, "env_spec", None) or dataset.spec.env_spec
        if spec is None:
            raise ValueError(
                "this Minari dataset records no environment spec: use "
                "Demonstrations.from_episodes(env_id, dataset.iterate_episodes())"
            )
        dataset_id = getattr(getattr(dataset, "spec", None), "dataset_id", None)
        space_dtype = getattr(dataset.observation_space, "dtype", None)
        return cls._from_arrays(
            spec.id,
            dataset.iterate_episodes(),
            observations=None,
            actions=None,
            rewards=None,
            dataset_id=dataset_id,
            algorithm_name=None,
            author=None,
            description=None,
            observation_dtype=np.float64 if space_dtype == np.float64 else np.float32,
            from_source=True,
        )

    def save(self, path: PathLike, *, dataset_id: Optional[str] = None) -> "Demonstrations":
        """Write a Minari dataset folder (replacing what was there in one atomic step), the
        observations in their dtype; returns the demonstrations as saved there.

        ``dataset_id``: the Minari id written. By default these demonstrations' own, except
        for demonstrations read from a folder or a Minari dataset, whose id names that
        source: they are saved as bco's default, ``bco/<env>-v0`` (a subset or a copy saved
        elsewhere is not the source)."""
        from bco.train import _text

        return Demonstrations(
            self._core.save(str(path), _text("dataset_id", dataset_id)), Path(path)
        )

    @property
    def observation_dtype(self) -> np.dtype:
        """The observations' dtype as stored: float32, or float64 (Gymnasium's MuJoCo envs)."""
        return np.dtype(self._core.observation_dtype)

    @property
    def path(self) -> Optional[Path]:
        """The folder these were loaded from or saved to, if any."""
        return self._path

    @property
    def env_id(self) -> str:
        return self._core.env_id

    @property
    def dataset_id(self) -> str:
        return self._core.dataset_id

    @property
    def total_steps(self) -> int:
        return self._core.total_steps

    @property
    def returns(self) -> np.ndarray:
        """Each episode's undiscounted return."""
        return np.asarray(self._core.returns, dtype=np.float64)

    @property
    def is_labeled(self) -> bool:
        """Every episode has its actions."""
        return self._core.is_labeled

    def without_actions(self) -> "Demonstrations":
        """The observation-only version (the paper's D_demo)."""
        return Demonstrations(self._core.without_actions())

    def head(self, n: int) -> "Demonstrations":
        """The first ``n`` episodes."""
        return Demonstrations(self._core.head(n))

    def __len__(self) -> int:
        return len(self._core)

    def __getitem__(self, i: int) -> Episode:
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"episode {i} of {len(self)}")
        return Episode(**self._core.episode(i))

    def __iter__(self) -> Iterator[Episode]:
        return (self[i] for i in range(len(self)))

    def __repr__(self) -> str:
        where = f", path={str(self._path)!r}" if self._path else ""
        return (
            f"Demonstrations(env_id={self.env_id!r}, episodes={len(self)}, "
            f"steps={self.total_steps}, labeled={self.is_labeled}{where})"
        )

    def _content_key(self) -> str:
        """A digest of every array, naming where in-memory demonstrations are cached."""
        h = hashlib.sha256(self.env_id.encode())
        for e in self:
            for a in (e.observations, e.actions, e.rewards, e.terminations, e.truncations):
                h.update(b"-" if a is None else np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:20]

    def _on_disk(self) -> Path:
        """A folder holding these demonstrations: theirs, or one under bco's cache named by
        their content (so that the same data gives the same run config, and resumes)."""
        if self._path is not None:
            return self._path
        cache = _bco.cache_dir()
        if cache is None:
            raise ValueError(
                "these demonstrations are in memory and there is no cache directory "
                "(no HOME): save them first, demos = demos.save(path)"
            )
        name = f"{self.env_id}-{self._content_key()}"
        # A file name of letters, digits, '.', '_' and '-' only (`py:MyRobot-v0` would put a
        # colon in it, which some file systems and tools refuse); a folder cached under the
        # former name is kept, so that the runs that name it resume.
        base = Path(cache) / "demonstrations"
        folder = base / re.sub(r"[^A-Za-z0-9._-]", "_", name)
        if not (folder / "data" / "metadata.json").exists() and (
            base / name / "data" / "metadata.json"
        ).exists():
            folder = base / name
        if not (folder / "data" / "metadata.json").exists():
            self._core.save(str(folder))
        return folder


def collect(
    env: Union[str, Callable[[], Any]],
    expert: PathLike,
    episodes: int,
    seed: int = 0,
    *,
    epsilon: Optional[float] = None,
    noise_variance: Optional[float] = None,
    dataset_id: Optional[str] = None,
    out: Optional[PathLike] = None,
    force: bool = False,
    threads: Optional[int] = None,
) -> Demonstrations:
    """Record ``episodes`` demonstrations of ``expert`` on ``env``, as ``bco demos collect``
    does (the same episodes for the same arguments, on any thread count).

    ``expert``: ``"scripted"`` (MountainCar), ``"random"``, or a policy file (``bco expert
    train``'s or ``bco train``'s ``policy.safetensors``);
    with ``epsilon`` (discrete actions: a random other action with this probability) or
    ``noise_variance`` (continuous actions: Gaussian noise, the paper's 0.04) it is an
    epsilon-expert. ``env``: any env [`bco.train()`][bco.train.train] takes. Episode ``i``
    starts from ``seed``'s ``i``-th reset seed. ``dataset_id``: the Minari id (default
    ``<env>/<expert>-v0``). ``out``: also write the dataset there as a Minari folder (an
    existing dataset is refused unless ``force``). The rollouts run in Rust with the GIL
    released; Ctrl-C stops them within about a second with KeyboardInterrupt.
    """
    from bco.envs import learner_env
    from bco.train import _count, _text

    if out is not None and not force and _bco.holds_dataset(os.fspath(out)):
        raise FileExistsError(
            f"{out} already holds a dataset; pass force=True to replace it, or choose another out"
        )
    core = _bco.collect(
        learner_env(env),
        os.fspath(expert),
        _count("episodes", episodes, optional=False),
        _count("seed", seed, optional=False),
        epsilon,
        noise_variance,
        _text("dataset_id", dataset_id),
        _count("threads", threads),
    )
    demos = Demonstrations(core)
    return demos.save(out) if out is not None else demos
