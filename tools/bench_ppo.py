"""Stable-Baselines3 PPO's training speed on one torch thread: environment steps per second
over a whole `learn` (rollouts and updates), SB3's defaults (n_steps 2048, batch 64, 10 epochs,
64-64 tanh networks).

    python3 tools/bench_ppo.py --env CartPole-v1 --steps 20480

Prints one line: `sb3 ppo <env>: <steps/s> steps/s`. tools/bench_ppo.sh runs it beside bco.
"""

import argparse
import time

import gymnasium as gym
import torch
from stable_baselines3 import PPO


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="CartPole-v1")
    p.add_argument("--steps", type=int, default=20480)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    env = gym.make(a.env)
    model = PPO("MlpPolicy", env, seed=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=a.steps)
    dt = time.perf_counter() - t0
    print(f"sb3 ppo {a.env}: {a.steps / dt:.1f} steps/s")


if __name__ == "__main__":
    main()
