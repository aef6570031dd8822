#!/usr/bin/env bash
# The first experiment of docs/getting-started.md: collect demonstrations, train BCO* from one
# labeled demonstration, report. CI runs it as written.
set -euo pipefail

# --8<-- [start:first]
bco demos collect --env MountainCar-v0 --expert scripted --epsilon 0.01 --episodes 30 --seed 0 --out demos
bco train --algo bco-star --env MountainCar-v0 --demos demos --labeled 1 --expert scripted --expert-epsilon 0.01 --out runs/star
bco report runs/star
# --8<-- [end:first]
test -s runs/star/summary.json
