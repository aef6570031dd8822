"""Tutorial: BCO* from your own logs (docs/tutorials/own-logs.md includes its sections).

Run after make_logs.py, in the same folder; CI runs both (crates/bco-py/tests/test_tutorials.py).
"""

# --8<-- [start:load]
from pathlib import Path

import numpy as np

import bco

episodes = []
for states_file in sorted(Path("logs").glob("episode-???.csv")):
    episode = {"observations": np.loadtxt(states_file, delimiter=",", skiprows=1)}
    actions_file = states_file.with_name(states_file.stem + "-actions.csv")
    if actions_file.exists():
        episode["actions"] = np.loadtxt(actions_file, dtype=np.int64, skiprows=1)
    episodes.append(episode)

demos = bco.Demonstrations.from_episodes("MountainCar-v0", episodes)
print(demos, "labeled:", sum(e.actions is not None for e in demos))
# --8<-- [end:load]
assert len(demos) == 30 and demos[0].actions is not None and demos[1].actions is None

# --8<-- [start:save]
demos.save("demos/mountaincar-logs")  # a Minari dataset: DIR/data/main_data.hdf5 + metadata

import minari

dataset = minari.MinariDataset("demos/mountaincar-logs/data")
print(dataset.total_episodes, "episodes,", dataset.total_steps, "steps, read by Minari")
# --8<-- [end:save]
assert dataset.total_episodes == 30
