"""Tutorial: reading a run's TensorBoard curves in Python (docs/tutorials/tensorboard.md).

Run after tensorboard.sh, in the same folder (it trained runs/tb-star there).
"""

# --8<-- [start:read]
import csv

from tbparse import SummaryReader

scalars = SummaryReader("runs/tb-star/tb").scalars  # a pandas DataFrame: step, tag, value
curve = scalars[scalars.tag == "eval/normalized_reward"]
print(curve[["step", "value"]].to_string(index=False))

with open("runs/tb-star/progress.csv", newline="") as f:
    rows = list(csv.DictReader(f))
print([(int(r["env_steps"]), float(r["normalized_reward"])) for r in rows])
# --8<-- [end:read]
assert list(curve.step) == [int(r["env_steps"]) for r in rows], (curve, rows)
assert all(abs(v - float(r["normalized_reward"])) < 1e-6 for v, r in zip(curve.value, rows))
