#!/usr/bin/env python3
"""Speed of bco's Python package beside the references, in one run (docs/benchmarks.md).

    python3 tools/bench_python.py [--rounds 5] [--steps 20000] [--only vec|single|predict]

Needs the package (`pip install ./crates/bco-py`), `envpool==1.2.5` and `stable-baselines3`
(`pip install envpool==1.2.5 stable-baselines3`). Every figure is the median of `--rounds`
rounds, the contenders alternated inside each round, so that the machine's noise hits both
alike; ratios are of those medians.

- vector envs: steps/s with random actions (drawn beforehand, the same for everyone), the
  same number of envs and threads: `bco.make_vec` against EnvPool's `make_gymnasium` and
  Gymnasium's `SyncVectorEnv`;
- one env from a Python loop: `gym.make("bco/CartPole-v1")` against `gym.make("CartPole-v1")`;
- `Policy.predict` on one observation against Stable-Baselines3's `predict`, the same
  network (64 x 64 tanh MLP, SB3's default: bco's CartPole PPO expert beside SB3's PPO actor);
- fidelity (`--only fidelity`): EnvPool cannot be put in a given MuJoCo state, so its MuJoCo
  envs are compared with Gymnasium's (and bco's) by the returns of the same random policy
  (uniform actions, 1000-step episodes): mean, std and Welch's t against Gymnasium.
"""

import argparse
import os
import statistics
import sys
import time

import gymnasium as gym
import numpy as np

import bco


def random_actions(space, n, steps, seed=0):
    space.seed(seed)
    return [np.stack([space.sample() for _ in range(n)]) for _ in range(steps)]


def time_vec(make, actions):
    env = make()
    env.reset(seed=0)
    step = env.step
    t0 = time.perf_counter()
    for a in actions:
        step(a)
    dt = time.perf_counter() - t0
    env.close()
    return len(actions) * len(actions[0]) / dt


def envpool_maker(env_id, n, threads):
    import envpool

    return lambda: envpool.make_gymnasium(env_id, num_envs=n, num_threads=threads, seed=0)


def vector(args):
    rows = []
    cases = [("HalfCheetah-v5", 16, 2), ("Ant-v5", 16, 2), ("CartPole-v1", 16, 2), ("MountainCar-v0", 16, 2)]
    for env_id, n, threads in cases:
        single = gym.make(f"bco/{env_id}").action_space
        steps = args.steps // n
        actions = random_actions(single, n, steps)
        makers = {
            "bco.make_vec": lambda: bco.make_vec(env_id, num_envs=n, num_threads=threads),
            "envpool": envpool_maker(env_id, n, threads),
            "SyncVectorEnv": lambda: gym.vector.SyncVectorEnv([lambda: gym.make(env_id)] * n),
        }
        results = {k: [] for k in makers}
        for _ in range(args.rounds):
            for name, make in makers.items():
                acts = actions if name != "SyncVectorEnv" else actions[: max(50, steps // 10)]
                results[name].append(time_vec(make, acts))
        med = {k: statistics.median(v) for k, v in results.items()}
        rows.append((env_id, n, threads, med))
        print(
            f"{env_id:16s} x{n} {threads} threads: bco {med['bco.make_vec']:10.0f}/s  "
            f"envpool {med['envpool']:10.0f}/s ({med['bco.make_vec'] / med['envpool']:.2f}x)  "
            f"SyncVectorEnv {med['SyncVectorEnv']:9.0f}/s "
            f"({med['bco.make_vec'] / med['SyncVectorEnv']:.1f}x)",
            flush=True,
        )
    return rows


def single(args):
    env_id = "CartPole-v1"
    space = gym.make(env_id).action_space
    space.seed(0)
    actions = [space.sample() for _ in range(args.steps)]

    def loop(make):
        env = make()
        env.reset(seed=0)
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        return len(actions) / (time.perf_counter() - t0)

    res = {"bco": [], "gymnasium": []}
    for _ in range(args.rounds):
        res["bco"].append(loop(lambda: gym.make(f"bco/{env_id}")))
        res["gymnasium"].append(loop(lambda: gym.make(env_id)))
    med = {k: statistics.median(v) for k, v in res.items()}
    print(
        f"{env_id} from a Python loop (gym.make, its wrappers): bco {med['bco']:.0f}/s  "
        f"gymnasium {med['gymnasium']:.0f}/s ({med['bco'] / med['gymnasium']:.2f}x)",
        flush=True,
    )
    return med


def predict(args):
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    env_id = "CartPole-v1"
    # bco's CartPole PPO expert: SB3's default actor, 64 x 64 tanh.
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ours = bco.Policy.load(os.path.join(root, "experts", "cartpole-v1-ppo", "policy.safetensors"))
    theirs = PPO("MlpPolicy", env_id, device="cpu", seed=0)
    obs = gym.make(env_id).reset(seed=0)[0]
    n = args.steps

    def clock(f):
        t0 = time.perf_counter()
        for _ in range(n):
            f(obs, deterministic=True)
        return (time.perf_counter() - t0) / n * 1e6

    res = {"bco": [], "sb3": []}
    for _ in range(args.rounds):
        res["bco"].append(clock(ours.predict))
        res["sb3"].append(clock(theirs.predict))
    med = {k: statistics.median(v) for k, v in res.items()}
    print(
        f"predict one observation (64x64 tanh MLP): bco {med['bco']:.1f} us  "
        f"SB3 {med['sb3']:.1f} us ({med['sb3'] / med['bco']:.1f}x)",
        flush=True,
    )
    return med


def fidelity(args):
    import envpool

    episodes = args.episodes
    for env_id in ("HalfCheetah-v5", "Ant-v5"):
        space = gym.make(env_id).action_space

        def returns_vec(env, seed):
            rng = np.random.default_rng(seed)
            env.reset(seed=seed)
            n = env.num_envs if hasattr(env, "num_envs") else 1
            total = np.zeros(n)
            out = []
            done = np.zeros(n, dtype=bool)
            while not done.all():
                a = rng.uniform(space.low, space.high, size=(n,) + space.shape).astype(np.float32)
                _, r, te, tr, _ = env.step(a)
                total += np.where(done, 0.0, r)
                done |= te | tr
            out.extend(total.tolist())
            return out

        def returns_gym(seed):
            env = gym.make(env_id)
            rng = np.random.default_rng(seed)
            out = []
            for k in range(episodes):
                env.reset(seed=seed + k)
                total, done = 0.0, False
                while not done:
                    a = rng.uniform(space.low, space.high).astype(np.float32)
                    _, r, te, tr, _ = env.step(a)
                    total += r
                    done = te or tr
                out.append(total)
            return out

        res = {
            "gymnasium": returns_gym(1),
            "bco": returns_vec(bco.make_vec(env_id, num_envs=episodes, num_threads=2), 2),
            "envpool": returns_vec(envpool.make_gymnasium(env_id, num_envs=episodes, seed=3), 3),
        }
        g = np.asarray(res["gymnasium"])
        line = [f"{env_id} random-policy returns over {episodes} episodes:"]
        for name, v in res.items():
            v = np.asarray(v)
            t = (v.mean() - g.mean()) / np.sqrt(v.var(ddof=1) / len(v) + g.var(ddof=1) / len(g))
            line.append(f"{name} {v.mean():.1f} ± {v.std(ddof=1):.1f}" + ("" if name == "gymnasium" else f" (t {t:+.2f})"))
        print("  ".join(line), flush=True)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--only", choices=["vec", "single", "predict", "fidelity"])
    p.add_argument("--episodes", type=int, default=64, help="fidelity: episodes per contender")
    args = p.parse_args()
    print(f"python {sys.version.split()[0]}, gymnasium {gym.__version__}, bco {bco.__version__}, "
          f"{os.cpu_count()} cores; medians of {args.rounds} alternated rounds", flush=True)
    if args.only in (None, "vec"):
        vector(args)
    if args.only in (None, "single"):
        single(args)
    if args.only in (None, "predict"):
        predict(args)
    if args.only in (None, "fidelity"):
        fidelity(args)


if __name__ == "__main__":
    main()
