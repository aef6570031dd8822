#!/usr/bin/env python3
"""Speed of bco on a user's own Gymnasium env, in one run.

    python3 tools/bench_own_env.py [--rounds 5] [--steps 50000] [--only bridge|iteration]
                                   [--clock wall|cpu] [--baseline OTHER_BUILD/_bco.abi3.so]

Needs the package built with the Python-env bridge (`pip install ./crates/bco-py`) and the
test envs of crates/bco-py/tests/point_mass.py (imported from there). Every figure is the
median of `--rounds` rounds, the contenders alternated inside each round.

(a) bridge: env steps of a random policy through the trivial ``Constant-v0`` env (a copy of a
    4-float array, reward 0), driven by bco's Rust loop, against the same loop in pure Python
    (``reset``/``step`` of ``gym.make("Constant-v0")``, wrappers and all) with a constant
    action and with a tiny NumPy policy. The goal: the bridge adds at most 1 us a step over
    the env's own Python cost. bco's side is timed by :func:`bridge_rollout_seconds`, around
    ``bco.evaluate``'s one call into Rust; where that gives no figure, by
    :func:`train_rollout_seconds`, from the normalization phase of two ``bco.train`` runs that
    differ only in the random policy's episode count (the difference of their wall times over
    the difference of their steps: nets, setup and I/O cancel).
(b) iteration: the wall time of one BCO* iteration (progress.csv's ``seconds``, iterations 1
    on, which include the fits, the evaluation and the rollouts) on PointMass-v0 through the
    bridge, on bco's built-in MountainCarContinuous-v0 (obs 2, act 1: the nearest sizes), and
    on Gymnasium's MountainCarContinuous-v0 through the bridge (``py:gymnasium:...``; the same
    task, so its difference to the built-in one is the bridge's cost in an iteration).
"""

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "crates" / "bco-py" / "tests"))
# Normalization constants are cached per env and seed: the benchmark's own cache, away from the user's.
os.environ.setdefault("BCO_CACHE_DIR", tempfile.mkdtemp(prefix="bco-bench-cache-"))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import bco  # noqa: E402
import point_mass  # noqa: E402  (registers PointMass-v0, Constant-v0)

CONSTANT = "Constant-v0"
CONSTANT_STEPS = 1000  # its time limit
#: The clock of (a)'s loops: wall time (the default, the goal's measure), or with
#: ``--clock cpu`` the process's CPU time (all its threads: bco's rollout thread, the Python
#: loop's one), which time spent waiting for a core on a shared machine does not inflate.
CLOCK = time.perf_counter


# --- (a) env steps through the bridge -------------------------------------------------------


def bridge_rollout_seconds(env_id: str, steps: int, seed: int = 0, ext=None):
    """The seconds bco takes to roll its random policy (uniform actions, drawn in Rust)
    through ``gym.make(env_id)`` for ``steps`` steps (whole 1000-step episodes, each from a
    seeded reset, as BCO*'s rollouts are), on one thread: ``bco.evaluate``'s loop, timed around
    the one call into Rust (the env registered with bco beforehand). ``ext``: another build of
    the extension module (``--baseline``), with the env registered in it as ``py:ENV_ID``."""
    from bco.envs import learner_env

    if ext is None:
        ext, bco_id = bco._bco, learner_env(env_id)
    else:
        bco_id = f"py:{env_id}"
    episodes = max(1, steps // CONSTANT_STEPS)
    t0 = CLOCK()
    ext.evaluate(bco_id, "random", episodes, seed, 1)
    return (CLOCK() - t0) * steps / (episodes * CONSTANT_STEPS)


def load_baseline(path: str, env_id: str):
    """Another build of bco's extension module (``_bco.abi3.so``, e.g. one of an earlier
    commit, copied away before the rebuild), loaded beside the installed one as
    ``bco_baseline._bco`` (its own registry, its own statics), with ``env_id`` registered in
    it: both builds then run in one process, alternated round by round, so that a busy
    machine slows both alike and their difference can be read pair by pair."""
    import functools
    import importlib.machinery
    import importlib.util
    import types

    sys.modules["bco_baseline"] = types.ModuleType("bco_baseline")
    sys.modules["bco_baseline"].__path__ = []
    loader = importlib.machinery.ExtensionFileLoader("bco_baseline._bco", path)
    spec = importlib.util.spec_from_file_location("bco_baseline._bco", path, loader=loader)
    ext = importlib.util.module_from_spec(spec)
    loader.exec_module(ext)
    ext.register_env(f"py:{env_id}", functools.partial(gym.make, env_id))
    return ext


def _constant_demos():
    """One 10-step episode of Constant-v0; rewards 1 so that the expert's return (10) differs
    from the random policy's (0) and normalized reward is defined."""
    return bco.Demonstrations.from_episodes(
        CONSTANT,
        [{
            "observations": np.zeros((11, 4), dtype=np.float32),
            "actions": np.zeros((10, 2), dtype=np.float32),
            "rewards": np.ones(10),
        }],
    )


def _bc_wall(demos, episodes: int, seed: int, out: Path) -> float:
    """Wall time of a minimal BC run on Constant-v0 whose normalization runs the random
    policy for ``episodes`` episodes of 1000 steps (with a seed of its own: never cached)."""
    t0 = time.perf_counter()
    bco.train(
        "bc", env=f"py:point_mass:{CONSTANT}", demos=demos, labeled=1, seed=0, out=out,
        threads=1, verbose=0,
        config={
            "bc": {"eval_episodes": 1, "policy_net": {"hidden": [4], "max_epochs": 1}},
            "normalization": {"episodes": episodes, "seed": seed},
        },
    )
    return time.perf_counter() - t0


def train_rollout_seconds(steps: int, seed: int, tmp: Path, demos) -> float:
    """bco's random-policy rollouts through the bridge, from two bco.train runs: the seconds
    of ``steps`` more steps (rounded to whole 1000-step episodes)."""
    extra = max(1, steps // CONSTANT_STEPS)
    small = _bc_wall(demos, 1, 1000 + 2 * seed, tmp / f"small-{seed}")
    big = _bc_wall(demos, 1 + extra, 1001 + 2 * seed, tmp / f"big-{seed}")
    return (big - small) * steps / (extra * CONSTANT_STEPS)


def python_rollout_seconds(steps: int, policy: str, seed: int = 0) -> float:
    """The same loop in pure Python: ``gym.make(Constant-v0)`` reset and stepped ``steps``
    times, with a constant action or a tiny NumPy policy (tanh of a 2x4 linear map)."""
    env = gym.make(CONSTANT)
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(2, 4)).astype(np.float32)
    const = np.zeros(2, dtype=np.float32)
    obs, _ = env.reset(seed=seed)
    step, reset, tanh = env.step, env.reset, np.tanh
    t0 = CLOCK()
    if policy == "constant":
        for _ in range(steps):
            obs, _, terminated, truncated, _ = step(const)
            if terminated or truncated:
                obs, _ = reset()
    else:
        for _ in range(steps):
            obs, _, terminated, truncated, _ = step(tanh(w @ obs))
            if terminated or truncated:
                obs, _ = reset()
    return CLOCK() - t0


def bridge(args):
    steps = args.steps
    res = {"python, constant action": [], "python, NumPy policy": [], "bco (bridge)": []}
    how = "bridge_rollout_seconds"
    baseline = load_baseline(args.baseline, CONSTANT) if args.baseline else None
    if baseline is not None:
        res["bco (baseline build)"] = []
    with tempfile.TemporaryDirectory(prefix="bco-bench-") as tmp:
        tmp = Path(tmp)
        demos = None
        for r in range(args.rounds):
            res["python, constant action"].append(python_rollout_seconds(steps, "constant", r))
            res["python, NumPy policy"].append(python_rollout_seconds(steps, "numpy", r))
            if baseline is not None and r % 2:  # the two builds in turn first
                res["bco (baseline build)"].append(
                    bridge_rollout_seconds(CONSTANT, steps, seed=r, ext=baseline))
            t = bridge_rollout_seconds(CONSTANT, steps, seed=r)
            if baseline is not None and not r % 2:
                res["bco (baseline build)"].append(
                    bridge_rollout_seconds(CONSTANT, steps, seed=r, ext=baseline))
            if t is None:
                how = "two bco.train runs' normalization (difference)"
                try:
                    demos = demos or _constant_demos()
                    t = train_rollout_seconds(steps, r, tmp, demos)
                except Exception as e:  # no bridge in this build: say so, time the rest
                    print(f"bco (bridge): not measurable: {type(e).__name__}: {e}", flush=True)
                    res.pop("bco (bridge)")
                    break
            res["bco (bridge)"].append(t)
        # Python rounds left after a failed bridge.
        for r in range(len(res["python, constant action"]), args.rounds):
            res["python, constant action"].append(python_rollout_seconds(steps, "constant", r))
            res["python, NumPy policy"].append(python_rollout_seconds(steps, "numpy", r))
    us = {k: statistics.median(v) / steps * 1e6 for k, v in res.items() if v}
    base = us["python, constant action"]
    clock = "wall time" if CLOCK is time.perf_counter else "process CPU time"
    print(f"\n(a) {CONSTANT}, {steps} steps a round, {clock}; bco timed by {how}")
    print(f"{'loop':28s} {'us/step':>9s} {'steps/s':>11s} {'over Python':>12s}")
    for k, v in us.items():
        print(f"{k:28s} {v:9.2f} {1e6 / v:11.0f} {v - base:+11.2f}us")
    if "bco (bridge)" in us:
        over = us["bco (bridge)"] - base
        verdict = "within" if over <= 1.0 else "OVER"
        print(f"bridge overhead {over:+.2f} us/step over the env's own Python cost: "
              f"{verdict} the 1 us goal")
    if baseline is not None and "bco (bridge)" in us:
        d = sorted((a - b) / steps * 1e6
                   for a, b in zip(res["bco (bridge)"], res["bco (baseline build)"]))
        print(f"this build - the baseline build, round by round: median {statistics.median(d):+.2f}"
              f" us/step (range {d[0]:+.2f} to {d[-1]:+.2f})")
    return us


# --- (b) one BCO* iteration -----------------------------------------------------------------

NET = {"hidden": [64, 64], "max_epochs": 100, "patience": 10}


def _star_config(iterations: int) -> dict:
    return {
        "bco_star": {
            "max_iterations": iterations,
            "patience": 0,
            "rollouts_per_iteration": 25,
            "exploration_noise_variance": 0.1,
            "eval_episodes": 20,
            "policy_net": NET,
            "inverse_net": NET,
        },
        "normalization": {"episodes": 50},
    }


def _episodes(env_id: str, n: int, expert) -> list:
    env = gym.make(env_id)
    out = []
    for i in range(n):
        obs, _ = env.reset(seed=i)
        observations, actions, rewards, terms, truncs = [obs], [], [], [], []
        done = False
        while not done:
            a = expert(obs)
            obs, r, te, tr, _ = env.step(a)
            observations.append(obs), actions.append(a), rewards.append(r)
            terms.append(te), truncs.append(tr)
            done = te or tr
        out.append({
            "observations": np.stack(observations), "actions": np.stack(actions),
            "rewards": np.asarray(rewards), "terminations": np.asarray(terms),
            "truncations": np.asarray(truncs),
        })
    return out


def _mcc_expert(obs):
    # bco's scripted MountainCarContinuous expert: push along the velocity.
    return np.array([1.0 if obs[1] >= 0 else -1.0], dtype=np.float32)


def iteration(args):
    cases = {
        "PointMass-v0 (py, obs 4 act 2)": ("PointMass-v0", "PointMass-v0",
                                           lambda o: point_mass.expert_action(o)),
        "MountainCarContinuous (built-in)": ("MountainCarContinuous-v0", "MountainCarContinuous-v0",
                                             _mcc_expert),
        "MountainCarContinuous (py:gymnasium)": ("py:gymnasium:MountainCarContinuous-v0",
                                                 "MountainCarContinuous-v0", _mcc_expert),
    }
    demos = {}
    for name, (env, demo_env, expert) in cases.items():
        try:
            demos[name] = bco.Demonstrations.from_episodes(demo_env, _episodes(demo_env, 20, expert))
        except Exception as e:
            print(f"{name}: no demonstrations yet: {type(e).__name__}: {e}", flush=True)
    seconds = {k: [] for k in demos}
    steps = {}
    work = {}
    with tempfile.TemporaryDirectory(prefix="bco-bench-") as tmp:
        for r in range(args.rounds):
            for k, name in enumerate(list(seconds)):
                env = cases[name][0]
                try:
                    run = bco.train(
                        "bco-star", env=env, demos=demos[name], labeled=1, seed=0,
                        out=Path(tmp) / f"round{r}-case{k}", threads=1,
                        config=_star_config(args.iterations), verbose=0,
                    )
                except Exception as e:
                    print(f"{name}: not measurable yet: {type(e).__name__}: {e}", flush=True)
                    seconds.pop(name)
                    continue
                rows = run.progress
                seconds[name].extend(row["seconds"] for row in rows[1:])
                steps[name] = statistics.median(
                    (b["env_steps"] - a["env_steps"]) + (b["eval_steps"] - a["eval_steps"])
                    for a, b in zip(rows, rows[1:])
                )
                work[name] = (
                    statistics.median(r["policy_epochs"] * r["policy_samples"] for r in rows[1:]),
                    statistics.median((row["inverse_epochs"] or 0) * (row["inverse_samples"] or 0)
                                      for row in rows[1:]),
                )
    print(f"\n(b) one BCO* iteration (iterations 1-{args.iterations}, medians over "
          f"{args.rounds} rounds; 64x64 nets, 25 rollouts, 20 evaluation episodes)")
    print(f"{'env':38s} {'s/iteration':>11s} {'env steps':>10s} {'policy fit':>11s} "
          f"{'inverse fit':>12s}")
    med = {}
    for name, v in seconds.items():
        if not v:
            continue
        med[name] = statistics.median(v)
        pw, iw = work[name]
        print(f"{name:38s} {med[name]:11.3f} {steps[name]:10.0f} {pw / 1e3:10.0f}k "
              f"{iw / 1e3:11.0f}k")
    print("(fits: samples x epochs)")
    a, b = "MountainCarContinuous (built-in)", "MountainCarContinuous (py:gymnasium)"
    if a in med and b in med:
        d = med[b] - med[a]
        print(f"the bridge in an iteration of the same task: {d:+.3f} s "
              f"({d / steps[b] * 1e6:+.1f} us per env step, Gymnasium's Python included)")
    return med


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--steps", type=int, default=50_000, help="(a): env steps a round")
    p.add_argument("--iterations", type=int, default=2, help="(b): BCO* iterations after 0")
    p.add_argument("--only", choices=["bridge", "iteration"])
    p.add_argument("--clock", choices=["wall", "cpu"], default="wall",
                   help="(a): wall time, or the process's CPU time (steadier on a busy machine)")
    p.add_argument("--baseline", metavar="SO",
                   help="(a): another build of the extension (a copy of bco/_bco.abi3.so), timed "
                        "beside the installed one, alternated, for the difference of the two")
    args = p.parse_args()
    global CLOCK
    CLOCK = time.perf_counter if args.clock == "wall" else time.process_time
    print(f"python {sys.version.split()[0]}, gymnasium {gym.__version__}, bco {bco.__version__}, "
          f"{os.cpu_count()} cores; medians of {args.rounds} alternated rounds", flush=True)
    if args.only in (None, "bridge"):
        bridge(args)
    if args.only in (None, "iteration"):
        iteration(args)


if __name__ == "__main__":
    main()
