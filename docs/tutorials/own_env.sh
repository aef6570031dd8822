#!/usr/bin/env bash
# Tutorial: BCO* on your own Gymnasium env, from the command line (docs/tutorials/own-env.md).
# Run after own_env.py, in the same folder (it saved demos/line-world there), beside
# line_world.py and line_world.toml.
set -euo pipefail

# --8<-- [start:cli]
bco run line_world.toml --out runs/line-world-cli
bco report runs/line-world-cli
# --8<-- [end:cli]
grep -q '"normalized_reward"' runs/line-world-cli/summary.json

# --8<-- [start:eval]
bco eval --env py:line_world:LineWorld-v0 --episodes 50 --seed 1 \
    --policy runs/line-world-cli/policy.safetensors
# --8<-- [end:eval]
