"""A user's own environment, as a tutorial's example: a point on a line that must reach 0.

Any Gymnasium env with Box or Discrete spaces and a time limit works the same way; this one is
small so that the tutorial runs in seconds.
"""

# --8<-- [start:env]
import gymnasium as gym
import numpy as np
from gymnasium import spaces


class LineWorld(gym.Env):
    """Push a point on [-1, 1] towards 0: actions 0 (left), 1 (stay), 2 (right)."""

    def __init__(self, step_size: float = 0.1):
        self.step_size = step_size
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Discrete(3)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-1.0, 1.0))
        return np.array([self.x], np.float32), {}

    def step(self, action):
        self.x = float(np.clip(self.x + self.step_size * (int(action) - 1), -1.0, 1.0))
        return np.array([self.x], np.float32), -abs(self.x), False, False, {}


gym.register("LineWorld-v0", entry_point=LineWorld, max_episode_steps=30)
# --8<-- [end:env]
