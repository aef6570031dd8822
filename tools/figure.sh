#!/usr/bin/env bash
# The figures of docs/results are sweep files (sweeps/NAME.toml, `bco sweep`); this runs one
# and writes its report:
#
#   tools/figure.sh mountaincar          # sweeps/mountaincar.toml, then its report
#   JOBS=1 tools/figure.sh ant           # runs side by side (default 2)
#
# NAME: mountaincar, mountaincar-fixed, halfcheetah, ant, ant-noiseless (any sweeps/*.toml).
# A figure's settings (K, seeds, iterations, baselines, steps, output root) are the sweep
# file's axes and keys, not environment variables: copy the file and edit it. KS, SEEDS,
# ITERATIONS, BASELINES, POLICY_EPOCHS, NOISE_VARIANCE, BCO_STEPS, OUT and THREADS in the
# environment are refused, so that none is silently ignored. Every run resumes; finished runs
# are skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
name=${1:?usage: tools/figure.sh NAME (a sweeps/NAME.toml: $(ls sweeps | sed 's/\.toml$//' | tr '\n' ' '))}
for old in KS SEEDS ITERATIONS BASELINES POLICY_EPOCHS NOISE_VARIANCE BCO_STEPS OUT THREADS; do
  if [ -n "${!old:-}" ]; then
    echo "tools/figure.sh: $old is not read: a figure's settings are its sweep file's keys; copy sweeps/$name.toml and set it there (README, Sweeps)" >&2
    exit 2
  fi
done
sweep=sweeps/$name.toml
[ -f "$sweep" ] || { echo "no sweep $sweep: use one of $(ls sweeps | tr '\n' ' ')" >&2; exit 2; }
cargo build --release --locked -p bco-cli >/dev/null 2>&1 || cargo build --release --locked -p bco-cli
target/release/bco sweep run "$sweep" --jobs "${JOBS:-2}"
target/release/bco sweep report "$sweep"
