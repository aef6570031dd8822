#!/usr/bin/env bash
# Stages in git the record of every finished run under the given sweep roots: the three files
# `bco sweep run` needs to find a run done and `bco sweep report` needs to draw it
# (config.toml, progress.csv, summary.json). A fresh clone then skips those runs and reports
# them. Unfinished runs (no summary.json), checkpoints and demonstrations are left out; the
# roots' .gitignore keeps everything else out of `git add`.
#
#   tools/record_runs.sh docs/results/comparison/runs/halfcheetah docs/results/comparison/runs/ant
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -gt 0 ] || { echo "usage: tools/record_runs.sh SWEEP_ROOT... (a sweep file's root)" >&2; exit 2; }
n=0
for root in "$@"; do
  [ -d "$root" ] || { echo "tools/record_runs.sh: no folder $root (a sweep file's root)" >&2; exit 2; }
  for summary in "$root"/*/summary.json; do
    [ -e "$summary" ] || continue
    run=$(dirname "$summary")
    git add -f "$run/config.toml" "$run/progress.csv" "$run/summary.json"
    n=$((n + 1))
  done
done
echo "staged the records of $n finished runs"
