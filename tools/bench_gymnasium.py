#!/usr/bin/env python3
"""Steps per second of Gymnasium envs (single thread): MountainCar-v0 and CartPole-v1 by default.

    python3 tools/bench_gymnasium.py [--steps 200000] [--envs HalfCheetah-v5,Ant-v5]

Each env comes from `gym.make` (TimeLimit, OrderEnforcing and PassiveEnvChecker included, as
the Rust `make` includes its time limit), steps a fixed sequence of random actions, and resets
when an episode ends. Prints one JSON line per env:
{"bench": "env_step", "impl": "gymnasium", "env": ..., "steps_per_s": ...}
(the `bench`/`impl` keys let tools/bench_envs.sh pair it with `bco bench`'s lines).
Compare with `cargo bench -p bco-envs --bench env_step`.
"""

import argparse
import json
import time

import gymnasium as gym
import numpy as np


def bench(env_id, steps, warmup=2000):
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    space = env.action_space
    if isinstance(space, gym.spaces.Discrete):
        actions = [int(a) for a in rng.integers(space.n, size=4096)]
    else:  # Box: uniform in the bounds, float32 as `action_space.sample()` gives
        actions = list(rng.uniform(space.low, space.high, size=(4096, *space.shape)).astype(np.float32))
    env.reset(seed=0)

    def run(n):
        for i in range(n):
            _, _, terminated, truncated, _ = env.step(actions[i % 4096])
            if terminated or truncated:
                env.reset()

    run(warmup)
    start = time.perf_counter()
    run(steps)
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--envs", default="MountainCar-v0,CartPole-v1", help="comma-separated ids")
    args = parser.parse_args()
    for env_id in args.envs.split(","):
        row = {"bench": "env_step", "impl": "gymnasium", "env": env_id}
        row["steps"] = args.steps
        row["steps_per_s"] = round(bench(env_id, args.steps), 1)
        print(json.dumps(row))


if __name__ == "__main__":
    main()
