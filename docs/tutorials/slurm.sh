#!/usr/bin/env bash
# Tutorial: sweeps on Slurm (docs/tutorials/slurm.md). Run from a folder holding bco's configs/
# and sweeps/ on a machine that submits to Slurm; CI runs it against a one-node Slurm
# (tools/slurm-local.sh, whose partition is `debug`: name yours with PARTITION=...).
set -euo pipefail
partition="${PARTITION:-debug}"

# --8<-- [start:dry-run]
bco sweep submit sweeps/mountaincar-small.toml --dry-run --cpus 1
# --8<-- [end:dry-run]
test -s runs/sweeps/mountaincar-small/sweep/array.sbatch

if ! command -v sbatch >/dev/null 2>&1; then
  echo "slurm.sh: no sbatch on this machine: the job scripts are written, nothing submitted"
  exit 0
fi

# --8<-- [start:submit]
bco sweep submit sweeps/mountaincar-small.toml --partition "$partition" --time 00:30:00 \
    --cpus 1 --throttle 4
bco sweep status sweeps/mountaincar-small.toml
# --8<-- [end:submit]

# --8<-- [start:wait]
until bco sweep status sweeps/mountaincar-small.toml | tail -n 1 | grep -q " 0 running, 0 pending"; do
    sleep 5
done
bco sweep status sweeps/mountaincar-small.toml
# --8<-- [end:wait]
bco sweep status sweeps/mountaincar-small.toml | tail -n 1 | grep -q "8 done"

# --8<-- [start:report]
bco sweep report sweeps/mountaincar-small.toml
# --8<-- [end:report]
