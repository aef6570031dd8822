#!/usr/bin/env bash
# Tutorial: BCO* from your own logs, from the command line (docs/tutorials/own-logs.md).
# Run after own_logs.py, in the same folder (it saved demos/mountaincar-logs there).
set -euo pipefail

# --8<-- [start:info]
bco demos info demos/mountaincar-logs
# --8<-- [end:info]

# --8<-- [start:train]
bco train --algo bco-star --env MountainCar-v0 --demos demos/mountaincar-logs --labeled 1 \
    --expert scripted --expert-epsilon 0.01 --max-iterations 2 --eval-episodes 100 \
    --seed 0 --out runs/logs-star
bco train --algo bc --env MountainCar-v0 --demos demos/mountaincar-logs --labeled 1 \
    --expert scripted --expert-epsilon 0.01 --eval-episodes 100 --seed 0 --out runs/logs-bc
bco report runs/logs-star runs/logs-bc
# --8<-- [end:train]
test -f runs/logs-star/summary.json && test -f runs/logs-bc/summary.json
