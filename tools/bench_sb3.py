#!/usr/bin/env python3
"""SB3 PPO's (or SAC's) wall time for the same steps on bco's Rust-stepped VecEnv against
SB3's make_vec_env over Gymnasium's own env, in one run on one machine, runs alternated.

    python3 tools/bench_sb3.py [--algo ppo] [--env HalfCheetah-v5] [--n-envs 16]
                               [--num-threads 2] [--steps 32768] [--repeats 3]
    python3 tools/bench_sb3.py --algo sac --n-envs 1 --steps 3000

Prints one JSON line per run and the medians: `bco` is
`bco.sb3.make_vec_env("bco/ENV", n_envs, num_threads)`, `dummy` SB3's
`make_vec_env("ENV", n_envs)` (a DummyVecEnv of Gymnasium's env, each in a Monitor) and
`subproc` the same with `vec_env_cls=SubprocVecEnv`. PPO's defaults but `n_steps` (so that
one rollout is 2048 steps over all envs), or SAC's (a gradient step per env step after 100
random ones), on the CPU with `--torch-threads` threads, seed 0. Needs stable-baselines3 and
mujoco (tools/requirements-python.txt) and the installed bco package.
"""

import argparse
import json
import statistics
import time
import warnings

import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import bco.sb3

warnings.filterwarnings("ignore")


def make(kind, env_id, n_envs, num_threads):
    if kind == "bco":
        return bco.sb3.make_vec_env(f"bco/{env_id}", n_envs=n_envs, num_threads=num_threads, seed=0)
    if kind == "dummy":
        return make_vec_env(env_id, n_envs=n_envs, seed=0)
    return make_vec_env(env_id, n_envs=n_envs, seed=0, vec_env_cls=SubprocVecEnv)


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
    args = p.parse_args()
    torch.set_num_threads(args.torch_threads)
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
