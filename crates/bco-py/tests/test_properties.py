"""Bad input, drawn rather than listed (Hypothesis).

- Misbehaving Gymnasium envs (NaN and infinite rewards or observations, wrong dtypes and
  shapes, complex numbers, flags that are not bools, malformed step tuples, exceptions) given
  to ``bco.evaluate`` and ``bco.collect``: each call returns exactly what the env returned, or
  raises a ValueError or TypeError naming the problem, or the env's own exception; never a NaN
  recorded, never an internal error, never a dead interpreter.
- ``bco.train``'s keywords and ``config``, and ``bco.Demonstrations.from_episodes``'s
  arguments, drawn: a complete run (or dataset) or the documented exception (ValueError for a
  bad value, TypeError for a wrong type, KeyError for a key the learner does not take,
  FileNotFoundError for a missing dataset), and a refused run writes nothing.

Each family runs in a child interpreter (this file run as a script), so that a crash is seen
as one, with the example that caused it. The draws are deterministic (``derandomize``, no
example database) and bounded, so CI runs the same examples each time.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import tempfile
import traceback
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bco

TESTS = Path(__file__).resolve().parent


def _settings(examples: int):
    return settings(
        max_examples=examples,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
        print_blob=False,
    )


def _say(what: str, example) -> None:
    """The example about to run, on stderr: the last one printed is the one that crashed."""
    print(f"{what}: {example!r}", file=sys.stderr, flush=True)


def _internal(e: BaseException) -> bool:
    return "internal error in bco" in str(e)


# --- Misbehaving envs -----------------------------------------------------------------------


class Raised(Exception):
    """An exception of the env's own."""


RAISES = {
    "ValueError": ValueError,
    "RuntimeError": RuntimeError,
    "KeyError": KeyError,
    "ZeroDivisionError": ZeroDivisionError,
    "AssertionError": AssertionError,
    "Raised": Raised,
}

OBS_FAULTS = [
    "nan", "inf", "-inf", "huge", "float64", "int64", "float16", "bool", "complex", "object",
    "str", "list", "tuple", "too_long", "too_short", "2d", "scalar", "none", "empty",
]
REWARD_FAULTS = [
    "nan", "inf", "-inf", "huge", "complex", "str", "none", "float32", "int64", "bool",
    "array1", "array0d",
]
FLAG_FAULTS = ["np_bool", "int", "none", "str", "array", "float"]
RESULT_FAULTS = ["4-tuple", "6-tuple", "list", "none", "info-none", "info-list"]


def _bad_obs(kind: str, good: np.ndarray):
    return {
        "nan": np.where(np.arange(good.size) == 0, np.nan, good).astype(np.float32),
        "inf": np.where(np.arange(good.size) == 0, np.inf, good).astype(np.float32),
        "-inf": np.where(np.arange(good.size) == 0, -np.inf, good).astype(np.float32),
        # Finite as a float64, infinite as bco's float32.
        "huge": np.full(good.size, 1e39),
        "float64": good.astype(np.float64),
        "int64": np.round(good * 10).astype(np.int64),
        "float16": good.astype(np.float16),
        "bool": good > 0,
        "complex": good.astype(np.complex64) + 1j,
        "object": good.astype(object),
        "str": good.astype(str),
        "list": [float(x) for x in good],
        "tuple": tuple(float(x) for x in good),
        "too_long": np.append(good, 0.5).astype(np.float32),
        "too_short": good[:-1],
        "2d": good.reshape(1, -1),
        "scalar": np.float32(good[0]) if good.size > 1 else float(good[0]),
        "none": None,
        "empty": np.zeros(0, np.float32),
    }[kind]


def _bad_reward(kind: str, good: float):
    return {
        "nan": math.nan,
        "inf": math.inf,
        "-inf": -math.inf,
        "huge": 1e308,
        "complex": complex(good, 1.0),
        "str": str(good),
        "none": None,
        "float32": np.float32(good),
        "int64": np.int64(round(good)),
        "bool": good > 0,
        "array1": np.array([good]),
        "array0d": np.array(good),
    }[kind]


def _bad_flag(kind: str, good: bool):
    return {
        "np_bool": np.bool_(good),
        "int": int(good),
        "none": None,
        "str": "yes" if good else "",
        "array": np.array([good]),
        "float": float(good),
    }[kind]


@st.composite
def plans(draw):
    """An env: its spaces, its time limit, and what goes wrong at which step (0: the reset)."""
    length = draw(st.integers(1, 6))
    step = st.integers(0, length)
    fault = st.one_of(
        st.tuples(st.just("obs"), step, st.sampled_from(OBS_FAULTS)),
        st.tuples(st.just("reward"), step.filter(bool), st.sampled_from(REWARD_FAULTS)),
        st.tuples(st.just("terminated"), step.filter(bool), st.sampled_from(FLAG_FAULTS)),
        st.tuples(st.just("truncated"), step.filter(bool), st.sampled_from(FLAG_FAULTS)),
        st.tuples(st.just("result"), step, st.sampled_from(RESULT_FAULTS)),
        st.tuples(st.just("raise"), step, st.sampled_from(sorted(RAISES))),
    )
    return {
        "obs_dim": draw(st.integers(1, 3)),
        "discrete": draw(st.booleans()),
        "length": length,
        # Where the episode ends of itself (terminated), if before the time limit.
        "terminates_at": draw(st.one_of(st.none(), st.integers(1, length))),
        "faults": draw(st.lists(fault, max_size=3)),
        "episodes": draw(st.integers(1, 3)),
        "call": draw(st.sampled_from(["evaluate", "collect"])),
        "by": draw(st.sampled_from(["id", "py:", "callable"])),
    }


class Misbehaving(gym.Env):
    """An env that does what its plan says; it logs what each episode returned (by reset seed)
    and what it raised."""

    log: dict = {}
    raised: list = []

    def __init__(self, plan):
        self.plan = plan
        dim = plan["obs_dim"]
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (dim,), np.float32)
        self.action_space = (
            gym.spaces.Discrete(3)
            if plan["discrete"]
            else gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        )
        self.faults = {}
        for what, at, kind in plan["faults"]:
            self.faults.setdefault(at, {})[what] = kind

    def _obs(self):
        return np.linspace(-0.5, 0.5, self.plan["obs_dim"], dtype=np.float32) * (
            1 - self.t / 10
        )

    def _raise_if_planned(self, fault):
        if "raise" in fault:
            e = RAISES[fault["raise"]](f"planned at step {self.t}")
            Misbehaving.raised.append(e)
            raise e

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.episode = Misbehaving.log.setdefault(seed, {"obs": [], "rewards": [], "flags": []})
        for values in self.episode.values():
            values.clear()
        fault = self.faults.get(0, {})
        self._raise_if_planned(fault)
        obs = self._obs()
        if "obs" in fault:
            obs = _bad_obs(fault["obs"], obs)
        self.episode["obs"].append(obs)
        result = fault.get("result")
        if result in ("none", "list", "4-tuple", "6-tuple"):
            return None if result == "none" else obs
        return obs, ({} if result != "info-list" else [])

    def step(self, action):
        self.t += 1
        fault = self.faults.get(self.t, {})
        self._raise_if_planned(fault)
        obs = self._obs()
        if "obs" in fault:
            obs = _bad_obs(fault["obs"], obs)
        reward = float(self.t) - 0.25
        if "reward" in fault:
            reward = _bad_reward(fault["reward"], reward)
        terminated = self.plan["terminates_at"] == self.t
        if "terminated" in fault:
            terminated = _bad_flag(fault["terminated"], terminated)
        truncated = False
        if "truncated" in fault:
            truncated = _bad_flag(fault["truncated"], truncated)
        self.episode["obs"].append(obs)
        self.episode["rewards"].append(reward)
        self.episode["flags"].append(terminated)
        # At the time limit Gymnasium's TimeLimit sets truncated itself, over the env's.
        if self.t < self.plan["length"]:
            self.episode["flags"].append(truncated)
        info = {}
        result = fault.get("result")
        if result == "4-tuple":
            return obs, reward, bool(terminated), info
        if result == "6-tuple":
            return obs, reward, terminated, truncated, info, info
        if result == "list":
            return [obs, reward, terminated, truncated, info]
        if result == "none":
            return None
        if result == "info-none":
            info = None
        if result == "info-list":
            info = []
        return obs, reward, terminated, truncated, info


_ENVS = iter(range(10**9))


def _taken_as_is(episode, obs_dim: int) -> list:
    """What in an episode the env returned that bco must refuse rather than record: an
    observation that is not obs_dim real numbers, finite as float32; a reward that is not a
    finite real number; a flag that is not a bool."""
    wrong = []
    for o in episode["obs"]:
        a = np.asarray(o) if o is not None else None
        if a is None or a.dtype.kind not in "biuf" or a.size != obs_dim:
            wrong.append(("observation", o))
        elif not np.all(np.isfinite(a.astype(np.float32))):
            wrong.append(("observation", o))
    for r in episode["rewards"]:
        if not isinstance(r, (int, float, np.integer, np.floating)) or not math.isfinite(r):
            wrong.append(("reward", r))
    for f in episode["flags"]:
        if not isinstance(f, (bool, np.bool_)):
            wrong.append(("flag", f))
    return wrong


def _check_recorded(plan, demos) -> None:
    """What bco recorded is exactly what the env returned (cast as bco casts: float32
    observations, float64 rewards), and nothing non-finite."""
    assert len(demos) == plan["episodes"], (len(demos), plan)
    for e in demos:
        returned = Misbehaving.log[e.seed]
        assert not _taken_as_is(returned, plan["obs_dim"]), _taken_as_is(returned, plan["obs_dim"])
        assert len(e) == len(returned["rewards"]), (len(e), returned)
        want_obs = [np.asarray(o, dtype=np.float32).ravel() for o in returned["obs"]]
        assert e.observations.shape == (len(want_obs), plan["obs_dim"]), e.observations.shape
        np.testing.assert_array_equal(e.observations, np.stack(want_obs))
        np.testing.assert_array_equal(
            e.rewards, np.asarray([float(r) for r in returned["rewards"]], dtype=np.float64)
        )
        assert np.all(np.isfinite(e.observations)) and np.all(np.isfinite(e.rewards))
        done = e.terminations[-1] or e.truncations[-1]
        assert done and not (e.terminations[:-1].any() or e.truncations[:-1].any()), e


def _check_evaluated(plan, result) -> None:
    episodes = [ep for ep in Misbehaving.log.values() if ep["rewards"]]
    assert result["episodes"] == plan["episodes"] == len(episodes), (result, len(episodes))
    returns = [sum(float(r) for r in ep["rewards"]) for ep in episodes]
    assert result["steps"] == sum(len(ep["rewards"]) for ep in episodes), result
    assert math.isclose(result["mean"], sum(returns) / len(returns), rel_tol=1e-12), (
        result,
        returns,
    )
    for ep in episodes:
        assert not _taken_as_is(ep, plan["obs_dim"]), _taken_as_is(ep, plan["obs_dim"])


def _from_gymnasium(e: BaseException) -> bool:
    """Raised inside Gymnasium (its env checker or wrappers, which stand between bco and the
    env): the env's exception as far as bco is concerned."""
    frames = traceback.extract_tb(e.__traceback__)
    return bool(frames) and f"{os.sep}gymnasium{os.sep}" in frames[-1].filename


@given(plans())
@_settings(150)
def _misbehaving_envs(plan) -> None:
    _say("plan", plan)
    Misbehaving.log = {}
    Misbehaving.raised = []
    gym_id = f"Misbehaving{next(_ENVS)}-v0"
    gym.register(gym_id, entry_point=lambda: Misbehaving(plan), max_episode_steps=plan["length"])
    env = {
        "id": gym_id,
        "py:": f"py:{gym_id}",
        "callable": lambda: gym.make(gym_id),
    }[plan["by"]]
    try:
        if plan["call"] == "evaluate":
            result = bco.evaluate(env, "random", episodes=plan["episodes"], seed=0, threads=1)
        else:
            result = bco.collect(env, "random", plan["episodes"], seed=0, threads=1)
    except BaseException as e:  # noqa: B036 (a KeyboardInterrupt or a panic is a finding too)
        assert not _internal(e), f"{type(e).__name__}: {e}"
        if Misbehaving.raised:
            raised = Misbehaving.raised[-1]
            assert e is raised or (type(e) is type(raised) and str(e) == str(raised)), (
                f"the env raised {raised!r}, the caller got {e!r}"
            )
            return
        if _from_gymnasium(e):
            return
        assert type(e) in (ValueError, TypeError), f"{type(e).__name__}: {e}"
        assert str(e), repr(e)
        assert plan["faults"], f"a well-behaved env was refused: {e}"
        return
    assert not Misbehaving.raised, f"the env raised {Misbehaving.raised!r}, bco returned"
    if plan["call"] == "evaluate":
        _check_evaluated(plan, result)
    else:
        _check_recorded(plan, result)


# --- bco.train's keywords and config ---------------------------------------------------------

# A run of a fraction of a second: BC on two demonstrations with a tiny network.
BASE_CONFIG = {
    "bc": {"eval_episodes": 1, "policy_net": {"hidden": [8], "max_epochs": 2, "batch_size": 16}},
    "normalization": {"episodes": 20},
}

# Values of the right type and a bad value (ValueError), of a wrong type (TypeError), and
# of either that a keyword may hold and still run.
BAD_COUNTS = [-1, -(2**31), 2**31, 2**63, 2**64, 10**30]
WRONG_TYPES = ["1", 1.5, math.nan, [], {}, 1 + 0j, b"1", object()]
KEYWORDS = {
    "labeled": ([0, 1, 2], BAD_COUNTS + [3]),
    "seed": ([0, 7, 2**62, np.int64(3)], [-1, 2**63, 2**64]),
    "demonstrations": ([None, 1, 2], BAD_COUNTS + [0, 3]),
    "eval_episodes": ([None, 1, 2], BAD_COUNTS + [0, 10**9]),
    "max_iterations": ([None], BAD_COUNTS + [0, 1]),
    "steps": ([None], BAD_COUNTS + [0, 1]),
    "threads": ([None, 1, 2], BAD_COUNTS + [0, 1025]),
    "expert_epsilon": ([None, 0.0, 0.01, 1.0], [-0.5, 1.5, math.nan, math.inf, -math.inf]),
    "expert": (["demos", "scripted"], ["", "nope", "scripted2", "demos "]),
    "algo": (["bc"], ["", "BC", "sac", "bco*x", "bco-star"]),
    "env": (["MountainCar-v0", "bco/MountainCar-v0"], ["", "Nope-v0", "CartPole-v1", "py:"]),
}
# The keywords that take a str, for which a number is a wrong type.
STRINGS = {"expert", "algo", "env"}
FLOATS = {"expert_epsilon"}

CONFIG_VALUES = st.one_of(
    st.sampled_from([0, -1, 1, 2**31, 2**63 - 1, 2**64, 0.0, -0.0, 1e308, 1e-320]),
    st.sampled_from([math.nan, math.inf, -math.inf]),
    st.sampled_from(["", "x", "cuda", "wgpu", "relu", True, False, None, [], [0], [2**31], {}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**70), 2**70),
)


# The keys of a config a call may set.
CONFIG_KEYS = [
    ("bc", "eval_episodes"),
    ("bc", "policy_net", "hidden"),
    ("bc", "policy_net", "max_epochs"),
    ("bc", "policy_net", "batch_size"),
    ("bc", "policy_net", "learning_rate"),
    ("bc", "policy_net", "validation_fraction"),
    ("bc", "policy_net", "patience"),
    ("bc", "policy_net", "min_delta"),
    ("bc", "policy_net", "device"),
    ("normalization", "episodes"),
    ("normalization", "seed"),
    ("normalization", "expert"),
    ("seed",),
    ("labeled",),
    ("threads",),
]


@st.composite
def train_calls(draw):
    """bco.train's arguments: the base run's, some keywords replaced by a drawn value (tagged
    with what it is: "ok", "value" or "type"), the config edited."""
    keywords, kinds = {}, {}
    for name in draw(st.lists(st.sampled_from(sorted(KEYWORDS)), max_size=3, unique=True)):
        good, bad = KEYWORDS[name]
        kind = draw(st.sampled_from(["ok", "ok", "value", "value", "type"]))
        if kind == "ok":
            value = draw(st.sampled_from(good))
        elif kind == "value":
            value = draw(st.sampled_from(bad))
        else:
            value = draw(st.sampled_from(WRONG_TYPES + ([1, 2.5] if name in STRINGS else [])))
            if name in FLOATS and isinstance(value, (int, float)) and not isinstance(value, bool):
                continue
        keywords[name], kinds[name] = value, kind
    config = {k: (dict(v) if isinstance(v, dict) else v) for k, v in BASE_CONFIG.items()}
    config["bc"] = {**BASE_CONFIG["bc"], "policy_net": dict(BASE_CONFIG["bc"]["policy_net"])}
    set_key = st.tuples(st.just("set"), st.sampled_from(CONFIG_KEYS), CONFIG_VALUES)
    edit = st.one_of(
        set_key,
        set_key,
        set_key,
        st.tuples(
            st.just("unknown"),
            st.sampled_from([(), ("bc",), ("bc", "policy_net"), ("normalization",)]),
            st.sampled_from(["nope", "eval_episode", "Hidden", "1"]),
        ),
        st.tuples(
            st.just("section"),
            st.sampled_from(["bco", "bco_star", "gail", "value_dice", "ppo"]),
            st.just({"eval_episodes": 1}),
        ),
        # The whole config replaced: None (the defaults) or a wrong type.
        st.tuples(st.just("whole"), st.just(()), st.sampled_from([None, [], "bc", 5])),
    )
    edits = draw(st.lists(edit, max_size=2))
    for edit in edits:
        what, path, value = edit
        if what == "whole":
            config = value
            break
        if what == "section":
            config[path] = value
            continue
        table = config
        for key in path[:-1] if what == "set" else path:
            table = table.setdefault(key, {}) if isinstance(table, dict) else table
        if not isinstance(table, dict):
            continue
        if what == "set":
            table[path[-1]] = value
        else:
            table[value] = 1
    demos = draw(st.sampled_from(["folder", "folder", "object", "missing", "a file", "empty"]))
    return {"keywords": keywords, "kinds": kinds, "config": config, "edits": edits, "demos": demos}


def _complete(out: Path) -> None:
    for f in ("config.toml", "progress.csv", "checkpoints/state.json", "summary.json",
              "policy.safetensors"):
        assert (out / f).is_file(), f"a run that returned has no {f}"


@given(train_calls())
@_settings(100)
def _train_calls(call) -> None:
    _say("train", call)
    root = Path(os.environ["BCO_PROPERTY_DIR"])
    out = Path(tempfile.mkdtemp(dir=root)) / "run"
    demos = {
        "folder": root / "demos",
        "object": bco.Demonstrations.load(root / "demos"),
        "missing": root / "no-such-demos",
        "a file": root / "demos" / "data" / "metadata.json",
        "empty": root / "empty",
    }[call["demos"]]
    kw = {"algo": "bc", "env": "MountainCar-v0", "labeled": 1, "seed": 0, **call["keywords"]}
    algo, env = kw.pop("algo"), kw.pop("env")
    kinds = set(call["kinds"].values())
    try:
        bco.train(algo, env, demos, out=out, config=call["config"], verbose=0, **kw)
    except BaseException as e:  # noqa: B036 (a panic's exception is a BaseException)
        assert not _internal(e), f"{type(e).__name__}: {e}"
        # ValueError for a bad value; TypeError only for a keyword of another type (or a
        # config that is not a dict); KeyError only for a key the learner does not take (an
        # unknown one, or another learner's section: [bc] for another algo);
        # FileNotFoundError only for a missing dataset.
        allowed = {ValueError}
        edits = {what for what, _, _ in call["edits"]}
        if "type" in kinds or not isinstance(call["config"], (dict, type(None))):
            allowed.add(TypeError)
        if edits & {"unknown", "section"} or call["kinds"].get("algo", "ok") != "ok":
            allowed.add(KeyError)
        # (A file where the dataset's folder goes: no such folder.)
        if call["demos"] in ("missing", "empty", "a file"):
            allowed.add(FileNotFoundError)
        names = sorted(a.__name__ for a in allowed)
        assert type(e) in allowed, f"{type(e).__name__} (not one of {names}): {e}"
        assert str(e), repr(e)
        assert not (out / "config.toml").exists(), f"refused ({e}), but wrote a run in {out}"
        return
    # Ran: nothing drawn was wrong, and the run is complete.
    assert kinds <= {"ok"}, f"bco.train took {call['keywords']!r}"
    _complete(out)


# --- Demonstrations.from_episodes -------------------------------------------------------------


def _arrays(steps: int, width: int, kind: str):
    base = np.linspace(-0.5, 0.5, (steps + 1) * width, dtype=np.float32).reshape(steps + 1, width)
    return {
        "ok": base,
        "float64": base.astype(np.float64),
        "int": np.round(base * 10).astype(np.int32),
        "nan": np.where(base == base.flat[0], np.nan, base),
        "inf": np.where(base == base.flat[0], np.inf, base),
        "width": np.zeros((steps + 1, width + 1), np.float32),
        "1d": base[:, 0],
        "3d": base[:, :, None],
        "empty": np.zeros((0, width), np.float32),
        "one": base[:1],
        "complex": base.astype(np.complex64) + 1j,
        "str": base.astype(str),
        "list": base.tolist(),
        "ragged": [list(r) + [0.0] * (i % 2) for i, r in enumerate(base.tolist())],
        "none": None,
    }[kind]


# What can be wrong in a from_episodes call, site by site (the valid value first).
CALL_SITES = {
    "env": ["MountainCar-v0", "bco/MountainCar-v0", "MountainCarContinuous-v0", "Nope-v0", "",
            5, None],
    "form": ["episodes", "parallel", "neither", "both", "no episodes"],
    "dtype": [None, np.float32, np.float64, "float32", np.int32, "nope", object, 5],
    "dataset_id": [None, "mountaincar/mine-v0", "", "x", "a/b/c-v0", "../up-v0", "no-version",
                   5],
}
EPISODE_SITES = {
    "observations": ["ok", "float64", "int", "nan", "inf", "width", "1d", "3d", "empty", "one",
                     "complex", "str", "list", "ragged", "none"],
    "actions": ["ok", "absent", "out", "negative", "float", "short", "long", "nan", "str",
                "2d"],
    "rewards": ["ok", "absent", "nan", "inf", "short", "long", "str", "complex"],
    "terminations": ["ok", "absent", "int", "short", "str", "float"],
    "truncations": ["ok", "absent", "int", "short", "str"],
}


@st.composite
def from_episodes_calls(draw):
    """A valid call (one to three episodes of MountainCar, the first labeled), then up to two
    of its arguments, or of an episode's arrays, made wrong."""
    n = draw(st.integers(1, 3))
    call = {key: values[0] for key, values in CALL_SITES.items()}
    call["episodes"] = [
        {"steps": draw(st.integers(1, 5)), **{key: "ok" for key in EPISODE_SITES}}
        for _ in range(n)
    ]
    for e in call["episodes"][1:]:
        e["actions"] = "absent"
    faults = draw(st.lists(
        st.one_of(
            st.sampled_from(sorted(CALL_SITES)).flatmap(
                lambda k: st.tuples(st.just(k), st.sampled_from(CALL_SITES[k][1:]))),
            st.tuples(st.integers(0, n - 1), st.sampled_from(sorted(EPISODE_SITES))).flatmap(
                lambda p: st.tuples(st.just(p), st.sampled_from(EPISODE_SITES[p[1]][1:]))),
        ),
        max_size=2,
    ))
    call["faults"] = faults
    for site, value in faults:
        if isinstance(site, tuple):
            if site[0] < len(call["episodes"]):
                call["episodes"][site[0]][site[1]] = value
        else:
            call[site] = value
    return call


def _episode_arrays(e, discrete_n=3):
    steps = e["steps"]
    obs = _arrays(steps, 2, e["observations"])
    actions = {
        "absent": None,
        "ok": np.arange(steps) % discrete_n,
        "out": np.full(steps, discrete_n),
        "negative": np.full(steps, -1),
        "float": np.full(steps, 0.5),
        "short": np.zeros(max(steps - 1, 0), np.int64),
        "long": np.zeros(steps + 1, np.int64),
        "nan": np.full(steps, np.nan),
        "str": np.array(["a"] * steps),
        "2d": np.zeros((steps, 2), np.int64),
    }[e["actions"]]
    rewards = {
        "absent": None,
        "ok": -np.ones(steps),
        "nan": np.full(steps, np.nan),
        "inf": np.full(steps, np.inf),
        "short": -np.ones(max(steps - 1, 0)),
        "long": -np.ones(steps + 1),
        "str": np.array(["x"] * steps),
        "complex": np.ones(steps, np.complex128) + 1j,
    }[e["rewards"]]
    flags = {
        "absent": None,
        "ok": np.arange(steps) == steps - 1,
        "int": (np.arange(steps) == steps - 1).astype(int),
        "short": np.zeros(max(steps - 1, 0), bool),
        "str": np.array(["no"] * steps),
        "float": (np.arange(steps) == steps - 1).astype(float),
    }
    return {
        "observations": obs,
        "actions": actions,
        "rewards": rewards,
        "terminations": flags[e["terminations"]],
        "truncations": flags.get(e["truncations"]),
    }


# Faults that must be refused: every one but those a reader may take as they are (another
# env whose spaces fit, float64 or integer observations, a list, 0/1 flags, no actions or
# rewards or flags, the parallel-lists form, a dtype given by name, a dataset id).
ACCEPTABLE = {
    "env": {"bco/MountainCar-v0", "MountainCarContinuous-v0"},
    "form": {"parallel"},
    "dtype": {np.float32, np.float64, "float32"},
    "dataset_id": set(CALL_SITES["dataset_id"]),
    "observations": {"float64", "int", "list"},
    "actions": {"absent"},
    "rewards": {"absent"},
    "terminations": {"absent", "int", "float"},
    "truncations": {"absent", "int"},
}
# Faults of type, for which a TypeError is right (a ValueError is never wrong).
WRONG_TYPES_IN_EPISODES = {"str", "complex", "none"}


def _site(site) -> str:
    return site[1] if isinstance(site, tuple) else site


@given(from_episodes_calls())
@_settings(150)
def _from_episodes_calls(call) -> None:
    _say("from_episodes", call)
    episodes = [_episode_arrays(e) for e in call["episodes"]]
    kwargs = {}
    if call["dtype"] is not None:
        kwargs["observation_dtype"] = call["dtype"]
    if call["dataset_id"] is not None:
        kwargs["dataset_id"] = call["dataset_id"]
    args = ()
    if call["form"] in ("episodes", "both"):
        args = (episodes,)
    if call["form"] in ("parallel", "both"):
        kwargs["observations"] = [e["observations"] for e in episodes]
    if call["form"] == "parallel":
        kwargs["actions"] = [e["actions"] for e in episodes]
        kwargs["rewards"] = [e["rewards"] for e in episodes]
    if call["form"] == "no episodes":
        args = ([],)
    # Faults that still stand (a later one at the same site replaces an earlier).
    faults = {}
    for site, value in call["faults"]:
        faults[site] = value
    # Only the parallel form's keys reach the parallel form.
    if call["form"] == "parallel":
        faults = {k: v for k, v in faults.items()
                  if _site(k) not in ("terminations", "truncations")}
    must_refuse = [
        (site, value) for site, value in faults.items()
        if value not in ACCEPTABLE[_site(site)]
        # MountainCarContinuous's actions are floats: a Discrete action there is wrong.
    ] + [("env", call["env"])] * (
        call["env"] == "MountainCarContinuous-v0"
        and any(e["actions"] != "absent" for e in call["episodes"])
    )
    try:
        demos = bco.Demonstrations.from_episodes(call["env"], *args, **kwargs)
    except BaseException as e:  # noqa: B036
        assert not _internal(e), f"{type(e).__name__}: {e}"
        wrong_type = any(
            (not isinstance(v, str) and _site(k) in ("env", "dataset_id"))
            or (_site(k) == "dtype" and v == 5)
            or v in WRONG_TYPES_IN_EPISODES
            for k, v in faults.items()
        )
        allowed = (ValueError, TypeError) if wrong_type else (ValueError,)
        assert type(e) in allowed, f"{type(e).__name__}: {e}"
        assert str(e), repr(e)
        assert must_refuse or faults, f"a valid call was refused: {e}"
        return
    assert not must_refuse, f"taken, with {must_refuse}"
    # Taken: what it holds is what was given.
    assert len(demos) == len(episodes) > 0
    for got, given_ in zip(demos, episodes):
        want = np.asarray(given_["observations"], dtype=demos.observation_dtype)
        assert got.observations.shape == want.shape, (got.observations.shape, want.shape)
        np.testing.assert_array_equal(got.observations, want)
        if given_["actions"] is not None:
            np.testing.assert_array_equal(got.actions, np.asarray(given_["actions"]))
        if given_["rewards"] is not None:
            np.testing.assert_array_equal(got.rewards, np.asarray(given_["rewards"], np.float64))


# --- The child interpreter ------------------------------------------------------------------

FAMILIES = {
    "envs": _misbehaving_envs,
    "train": _train_calls,
    "from_episodes": _from_episodes_calls,
}


def _child(family: str, tmp_path: Path) -> None:
    """Run one family in a child interpreter: a failure or a crash there fails here, with the
    last example it began."""
    env = {**os.environ, "BCO_PROPERTY_DIR": str(tmp_path), "PYTHONWARNINGS": "ignore"}
    done = subprocess.run(
        [sys.executable, __file__, family],
        capture_output=True, text=True, timeout=900, env=env, cwd=TESTS,
    )
    if done.returncode == 0:
        return
    last = [line for line in done.stderr.splitlines() if line.startswith(("plan:", "train:",
                                                                          "from_episodes:"))]
    why = (
        f"the interpreter died of signal {-done.returncode}"
        if done.returncode < 0
        else f"exit status {done.returncode}"
    )
    tail = "\n".join(done.stderr.splitlines()[-60:])
    raise AssertionError(
        f"{family}: {why}; last example begun: {last[-1] if last else None}\n{tail}"
    )


def test_misbehaving_envs_are_refused_or_read_exactly(tmp_path):
    _child("envs", tmp_path)


def test_train_keywords_and_config_raise_the_documented_exceptions(tmp_path):
    _child("train", tmp_path)


def test_from_episodes_arguments_raise_the_documented_exceptions(tmp_path):
    _child("from_episodes", tmp_path)


# --- What the properties found, pinned -------------------------------------------------------


def test_from_episodes_refuses_what_a_cast_would_change_in_silence():
    obs = np.zeros((3, 2), np.float32)

    def episode(**fields):
        return bco.Demonstrations.from_episodes("MountainCar-v0", [{"observations": obs, **fields}])

    for bad, words in [
        ({"actions": np.array([0.5, 1.0])}, "action 0.5 is not a whole number"),
        ({"actions": np.array([np.nan, 1.0])}, "action NaN is not a whole number"),
        ({"rewards": np.array([1 + 1j, 2.0])}, "rewards are complex"),
        ({"terminations": np.array([0.0, 0.5])}, "terminations must be bools (or 0 and 1)"),
    ]:
        with pytest.raises(ValueError, match=re.escape(words)):
            episode(**bad)
    with pytest.raises(TypeError, match="rewards have dtype <U1: give numbers"):
        episode(rewards=np.array(["a", "b"]))
    with pytest.raises(ValueError, match=re.escape("observations have shape (3,)")):
        bco.Demonstrations.from_episodes("MountainCar-v0", [{"observations": obs[:, 0]}])
    with pytest.raises(ValueError, match="observations are complex"):
        bco.Demonstrations.from_episodes("MountainCar-v0", [{"observations": obs + 1j}])
    with pytest.raises(ValueError, match="observation_dtype 'nope' is not a dtype"):
        bco.Demonstrations.from_episodes("MountainCar-v0", [{"observations": obs}],
                                         observation_dtype="nope")
    # Whole-numbered floats are actions still; 0/1 flags are flags.
    demos = episode(actions=np.array([2.0, 0.0]), terminations=np.array([0, 1]))
    assert demos[0].actions.tolist() == [2, 0] and demos[0].terminations.tolist() == [False, True]


def test_train_keywords_out_of_range_and_bad_env_ids_are_value_errors(tmp_path):
    demos = tmp_path / "demos"
    bco.collect("MountainCar-v0", "scripted", 2, seed=0, out=demos)
    for keyword, value in [("labeled", -1), ("demonstrations", -1), ("seed", 2**64),
                           ("eval_episodes", 10**30)]:
        with pytest.raises(ValueError, match=f"{keyword} = "):
            bco.train("bc", "MountainCar-v0", demos, out=tmp_path / "a", **{keyword: value})
    with pytest.raises(TypeError, match="labeled must be an int, not a bool"):
        bco.train("bc", "MountainCar-v0", demos, labeled=True, out=tmp_path / "a")
    with pytest.raises(TypeError, match="config must be a dict"):
        bco.train("bc", "MountainCar-v0", demos, out=tmp_path / "a", config=[])
    for env in ("py:", "py:Nope-v0", "py:no_such_module:Env-v0"):
        with pytest.raises(ValueError, match="environment id"):
            bco.train("bc", env, demos, out=tmp_path / "a")
    with pytest.raises(ValueError, match="episodes = -1"):
        bco.evaluate("MountainCar-v0", episodes=-1)
    with pytest.raises(ValueError, match="normalization.expert"):
        bco.train("bc", "MountainCar-v0", demos, out=tmp_path / "b", expert="nope")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def _prepare(root: Path) -> None:
    """The train family's demonstrations and folders."""
    if not (root / "demos").exists():
        bco.collect("MountainCar-v0", "scripted", 2, seed=0, out=root / "demos")
    (root / "empty").mkdir(exist_ok=True)


if __name__ == "__main__":
    import warnings

    warnings.simplefilter("ignore")
    gym.logger.min_level = 40
    root = Path(os.environ.get("BCO_PROPERTY_DIR") or tempfile.mkdtemp())
    os.environ["BCO_PROPERTY_DIR"] = str(root)
    os.environ.setdefault("BCO_CACHE_DIR", str(root / "cache"))
    _prepare(root)
    FAMILIES[sys.argv[1]]()
