"""Stable-Baselines3 SAC's training speed on one torch thread: environment steps per second
after `learning_starts` (one gradient step per env step), SB3's defaults otherwise.

    python3 tools/bench_sac.py --env HalfCheetah-v5 --learning-starts 1000 --steps 3000

Prints one line: `sb3 sac <env>: <steps/s> steps/s`. tools/bench_sac.sh runs it beside bco.
"""

import argparse
import time

import gymnasium as gym
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback


class Clock(BaseCallback):
    """Time from the first step past learning_starts to the end."""

    def __init__(self, start):
        super().__init__()
        self.start_step = start
        self.t0 = None

    def _on_step(self):
        if self.t0 is None and self.num_timesteps == self.start_step:
            self.t0 = time.perf_counter()
        return True


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument(
        "--flush-denormal",
        action="store_true",
        help="torch.set_flush_denormal(True), as bco flushes subnormals in its gradient steps",
    )
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    if a.flush_denormal:
        torch.set_flush_denormal(True)
    env = gym.make(a.env)
    model = SAC("MlpPolicy", env, learning_starts=a.learning_starts, seed=0, device="cpu")
    clock = Clock(a.learning_starts)
    model.learn(total_timesteps=a.steps, callback=clock)
    dt = time.perf_counter() - clock.t0
    print(f"sb3 sac {a.env}: {(a.steps - a.learning_starts) / dt:.1f} steps/s")


if __name__ == "__main__":
    main()
