"""Tutorial: logs as a robot would write them (docs/tutorials/own-logs.md), made here with
Gymnasium's MountainCar-v0 so that the tutorial has data: one CSV of states per episode
(position, velocity), and for one episode a CSV of the actions taken too.
"""

# --8<-- [start:logs]
from pathlib import Path

import gymnasium as gym
import numpy as np

logs = Path("logs")
logs.mkdir(exist_ok=True)
env = gym.make("MountainCar-v0")
for episode in range(30):
    obs, _ = env.reset(seed=1000 + episode)
    states, actions = [obs], []
    done = False
    while not done:
        action = 2 if obs[1] >= 0 else 0  # push the way the car moves
        obs, _, terminated, truncated, _ = env.step(action)
        states.append(obs)
        actions.append(action)
        done = terminated or truncated
    np.savetxt(logs / f"episode-{episode:03}.csv", np.array(states), delimiter=",",
               header="position,velocity", comments="")
    if episode == 0:
        np.savetxt(logs / "episode-000-actions.csv", np.array(actions), fmt="%d",
                   header="action", comments="")
# --8<-- [end:logs]
