#!/usr/bin/env python3
"""SB3 PPO's (or SAC's) wall time for the same steps on bco's Rust-stepped VecEnv against
SB3's make_vec_env over Gymnasium's own env, in one run on one machine, runs alternated; with
--curves, their learning curves over seeds instead.

    python3 tools/bench_sb3.py [--algo ppo] [--env HalfCheetah-v5] [--n-envs 16]
                               [--num-threads 2] [--steps 32768] [--repeats 3]
    python3 tools/bench_sb3.py --algo sac --n-envs 1 --steps 3000
    python3 tools/bench_sb3.py --curves --algo ppo --env CartPole-v1 --seeds 5 --steps 50000 \
        --eval-freq 5000 [--csv FILE] [--md FILE]

Prints one JSON line per run and the medians: `bco` is
`bco.sb3.make_vec_env("bco/ENV", n_envs, num_threads)`, `dummy` SB3's
`make_vec_env("ENV", n_envs)` (a DummyVecEnv of Gymnasium's env, each in a Monitor) and
`subproc` the same with `vec_env_cls=SubprocVecEnv`. PPO's defaults but `n_steps` (so that
one rollout is 2048 steps over all envs), or SAC's (a gradient step per env step after 100
random ones), on the CPU with `--torch-threads` threads, seed 0. Needs stable-baselines3 and
mujoco (tools/requirements-python.txt) and the installed bco package.

--curves: for each seed s in 0..SEEDS-1, trains on `bco` and on `dummy` (alternated, seed s
for the model and the VecEnv) and evaluates the policy at step 0 and every EVAL_FREQ steps:
EVAL_EPISODES deterministic episodes of Gymnasium's own env (`gymnasium.make(ENV)` in a
Monitor, seeded 10,000 at each evaluation, so every evaluation of every run starts from the
same states): only the training env differs. bco's envs are Gymnasium's dynamics but draw
their random starts from bco's own generator, so a seed gives another run on each VecEnv: the
runs are compared as distributions over seeds. Hyperparameters are rl-zoo's where
`ZOO` has the env (PPO CartPole-v1: 8 envs, n_steps 32, ...; SAC Pendulum-v1: learning rate
1e-3), SB3's defaults otherwise. Prints a JSON line per evaluation, then a markdown table per
checkpoint (mean +- std over seeds of each VecEnv's evaluation return, the difference of the
means, Welch's t-test p-value) and the same for each run's mean over its checkpoints (the
area under its curve) and its last evaluation; --csv and --md write them to files.
"""

import argparse
import csv
import json
import math
import statistics
import time
import warnings

import gymnasium as gym
import numpy as np
import torch
from scipy import stats
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import bco.sb3

warnings.filterwarnings("ignore")


def make(kind, env_id, n_envs, num_threads, seed=0):
    if kind == "bco":
        return bco.sb3.make_vec_env(f"bco/{env_id}", n_envs=n_envs, num_threads=num_threads,
                                    seed=seed)
    if kind == "dummy":
        return make_vec_env(env_id, n_envs=n_envs, seed=seed)
    return make_vec_env(env_id, n_envs=n_envs, seed=seed, vec_env_cls=SubprocVecEnv)


def _linear(start):
    """rl-zoo's `lin_X`: X at the start, decaying linearly to 0."""
    return lambda progress_remaining: progress_remaining * start


#: rl-zoo's tuned hyperparameters (hyperparams/ppo.yml, sac.yml), with their env count.
ZOO = {
    ("ppo", "CartPole-v1"): dict(
        n_envs=8, n_steps=32, batch_size=256, gae_lambda=0.8, gamma=0.98, n_epochs=20,
        ent_coef=0.0, learning_rate=_linear(1e-3), clip_range=_linear(0.2),
    ),
    ("sac", "Pendulum-v1"): dict(n_envs=1, learning_rate=1e-3),
}

EVAL_SEED = 10_000


class _Evaluate(BaseCallback):
    """Evaluates the policy at step 0 and each time the steps pass a multiple of `freq`."""

    def __init__(self, env_id, freq, episodes, record):
        super().__init__()
        self.env_id, self.freq, self.episodes, self.record = env_id, freq, episodes, record
        self.next = 0

    def _evaluate(self):
        env = DummyVecEnv([lambda: Monitor(gym.make(self.env_id))])
        env.seed(EVAL_SEED)
        returns, _ = evaluate_policy(self.model, env, n_eval_episodes=self.episodes,
                                     deterministic=True, return_episode_rewards=True)
        env.close()
        self.record(self.num_timesteps, float(np.mean(returns)))
        self.next += self.freq

    def _on_training_start(self):
        self._evaluate()

    def _on_step(self):
        if self.num_timesteps >= self.next:
            self._evaluate()
        return True


def _welch(a, b):
    """Welch's t-test p-value of two samples; 1 where both are constant and equal, 0 where
    constant and unequal (scipy's t is undefined there)."""
    if np.var(a) == 0 and np.var(b) == 0:
        return 1.0 if np.mean(a) == np.mean(b) else 0.0
    return float(stats.ttest_ind(a, b, equal_var=False).pvalue)


def _stat_row(label, a, b):
    sd = lambda x: statistics.stdev(x) if len(x) > 1 else 0.0  # noqa: E731
    return {
        "checkpoint": label,
        "bco_mean": statistics.fmean(a), "bco_std": sd(a),
        "dummy_mean": statistics.fmean(b), "dummy_std": sd(b),
        "diff": statistics.fmean(a) - statistics.fmean(b), "welch_p": _welch(a, b),
    }


def curves(args):
    """Learning curves over seeds on bco's VecEnv and on SB3's make_vec_env (DummyVecEnv)."""
    kinds = ["bco", "dummy"]
    hyper = dict(ZOO.get((args.algo, args.env), {"n_envs": args.n_envs}))
    n_envs = hyper.pop("n_envs")
    algo = PPO if args.algo == "ppo" else SAC
    evals = {k: {} for k in kinds}  # kind -> seed -> [(step, mean return)]
    start_all = time.perf_counter()
    for seed in range(args.seeds):
        for kind in kinds:
            torch.manual_seed(seed)
            venv = make(kind, args.env, n_envs, args.num_threads, seed)
            model = algo("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **hyper)
            curve = evals[kind].setdefault(seed, [])

            def record(step, ret, kind=kind, seed=seed, curve=curve):
                curve.append((step, ret))
                print(json.dumps({"bench": f"sb3_{args.algo}_curve", "vec_env": kind,
                                  "env": args.env, "seed": seed, "step": step,
                                  "eval_return": ret}), flush=True)

            start = time.perf_counter()
            model.learn(total_timesteps=args.steps,
                        callback=_Evaluate(args.env, args.eval_freq, args.eval_episodes, record))
            print(json.dumps({"bench": f"sb3_{args.algo}_curve", "vec_env": kind, "seed": seed,
                              "seconds": time.perf_counter() - start}), flush=True)
            venv.close()
    rows = []
    steps = [s for s, _ in evals["bco"][0]]
    for i, step in enumerate(steps):
        a = [evals["bco"][s][i][1] for s in range(args.seeds)]
        b = [evals["dummy"][s][i][1] for s in range(args.seeds)]
        assert all(evals[k][s][i][0] == step for k in kinds for s in range(args.seeds))
        rows.append(_stat_row(step, a, b))
    for label, pick in (("mean over checkpoints", lambda c: statistics.fmean(r for _, r in c)),
                        ("last", lambda c: c[-1][1])):
        rows.append(_stat_row(label, [pick(evals["bco"][s]) for s in range(args.seeds)],
                              [pick(evals["dummy"][s]) for s in range(args.seeds)]))
    header = (f"{args.algo.upper()} {args.env}, {args.seeds} seeds, {args.steps} steps, "
              f"{n_envs} envs, {args.eval_episodes} deterministic eval episodes; "
              f"{time.perf_counter() - start_all:.0f} s in all")
    lines = [header, "",
             "| step | bco mean ± std | DummyVecEnv mean ± std | difference | Welch p |",
             "|---|---:|---:|---:|---:|"]
    for r in rows:
        step = f"{r['checkpoint']:,}" if isinstance(r["checkpoint"], int) else r["checkpoint"]
        lines.append(f"| {step} | {r['bco_mean']:.1f} ± {r['bco_std']:.1f} | "
                     f"{r['dummy_mean']:.1f} ± {r['dummy_std']:.1f} | {r['diff']:+.1f} | "
                     f"{r['welch_p']:.2f} |")
    table = "\n".join(lines)
    print(table)
    if args.md:
        with open(args.md, "w") as f:
            f.write(table + "\n")
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if any(math.isnan(r["welch_p"]) for r in rows):
        print("warning: a p-value is undefined (one seed gives no spread to test against)")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=["ppo", "sac"], default="ppo")
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--n-envs", type=int, default=16)
    p.add_argument("--num-threads", type=int, default=2)
    p.add_argument("--steps", type=int, default=32768)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--kinds", default="bco,dummy,subproc")
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch's threads (1: a 64 x 64 MLP gains nothing from more)")
    p.add_argument("--curves", action="store_true",
                   help="learning curves over seeds on bco and dummy instead of wall times")
    p.add_argument("--seeds", type=int, default=5, help="--curves: seeds 0..SEEDS-1")
    p.add_argument("--eval-freq", type=int, default=5000, help="--curves: steps between evals")
    p.add_argument("--eval-episodes", type=int, default=10, help="--curves: episodes an eval")
    p.add_argument("--csv", help="--curves: write the table as CSV here")
    p.add_argument("--md", help="--curves: write the markdown table here")
    args = p.parse_args()
    torch.set_num_threads(args.torch_threads)
    if args.curves:
        curves(args)
        return
    kinds = args.kinds.split(",")
    seconds = {k: [] for k in kinds}
    for r in range(args.repeats):
        for kind in kinds:
            torch.manual_seed(0)
            venv = make(kind, args.env, args.n_envs, args.num_threads)
            if args.algo == "ppo":
                model = PPO("MlpPolicy", venv, n_steps=max(2048 // args.n_envs, 1), seed=0,
                            device="cpu", verbose=0)
            else:
                model = SAC("MlpPolicy", venv, learning_starts=100, seed=0, device="cpu",
                            verbose=0)
            start = time.perf_counter()
            model.learn(total_timesteps=args.steps)
            s = time.perf_counter() - start
            venv.close()
            seconds[kind].append(s)
            print(json.dumps({"bench": f"sb3_{args.algo}", "vec_env": kind, "env": args.env,
                              "n_envs": args.n_envs, "steps": args.steps, "repeat": r,
                              "seconds": s, "torch_threads": torch.get_num_threads()}),
                  flush=True)
    med = {k: statistics.median(v) for k, v in seconds.items()}
    for k in kinds:
        line = f"{k}: median {med[k]:.2f} s ({args.steps / med[k]:,.0f} steps/s)"
        if k != "bco" and "bco" in med:
            line += f", {med[k] / med['bco']:.2f}x bco's time"
        print(line)


if __name__ == "__main__":
    main()
