#!/usr/bin/env bash
# Tutorial: reproducing the paper's figures (docs/tutorials/paper-figures.md). Run from a folder
# holding bco's configs/ and sweeps/ (a clone's root); CI runs it on a copy of them.
set -euo pipefail

# --8<-- [start:plan]
bco sweep plan sweeps/mountaincar.toml
# --8<-- [end:plan]

# --8<-- [start:run]
bco sweep plan sweeps/mountaincar-small.toml
bco sweep run sweeps/mountaincar-small.toml --jobs 2
# --8<-- [end:run]

# --8<-- [start:report]
bco sweep report sweeps/mountaincar-small.toml
ls runs/sweeps/mountaincar-small
# --8<-- [end:report]
test -s runs/sweeps/mountaincar-small/results.csv
test -s runs/sweeps/mountaincar-small/normalized-reward.svg

# --8<-- [start:again]
bco sweep run sweeps/mountaincar-small.toml --jobs 2   # every run done: nothing to do
# --8<-- [end:again]

# --8<-- [start:seeds]
bco demos collect --env MountainCar-v0 --expert scripted --epsilon 0.01 --episodes 30 \
    --seed 0 --out runs/demo/demos
bco run configs/mountaincar-demo.toml --seeds 0-1 --out runs/demo/bco-star
bco report runs/demo/bco-star-seed* --csv runs/demo/results.csv --plot runs/demo/figure.svg \
    --x env-steps
# --8<-- [end:seeds]
test -s runs/demo/figure.svg
