#!/usr/bin/env bash
# The figures of docs/results are sweep files now (sweeps/NAME.toml, `bco sweep`); this runs
# one and writes its report, as the former script did:
#
#   tools/figure.sh mountaincar          # sweeps/mountaincar.toml, then its report
#   JOBS=1 tools/figure.sh ant           # runs side by side (default 2)
#
# NAME: mountaincar, mountaincar-fixed, halfcheetah, ant, ant-noiseless (any sweeps/*.toml).
# The settings the old script took from the environment (KS, SEEDS, ITERATIONS, BASELINES,
# POLICY_EPOCHS, NOISE_VARIANCE, BCO_STEPS, OUT) are the sweep file's axes and keys: copy
# the file and edit it. Every run resumes; finished runs are skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
name=${1:?usage: tools/figure.sh NAME (a sweeps/NAME.toml: $(ls sweeps | sed 's/\.toml$//' | tr '\n' ' '))}
for old in KS SEEDS ITERATIONS BASELINES POLICY_EPOCHS NOISE_VARIANCE BCO_STEPS OUT THREADS; do
  if [ -n "${!old:-}" ]; then
    echo "tools/figure.sh: $old is gone: the figures are sweep files now; copy sweeps/$name.toml and set it there (README, Sweeps)" >&2
    exit 2
  fi
done
sweep=sweeps/$name.toml
[ -f "$sweep" ] || { echo "no sweep $sweep: use one of $(ls sweeps | tr '\n' ' ')" >&2; exit 2; }
cargo build --release --locked -p bco-cli >/dev/null 2>&1 || cargo build --release --locked -p bco-cli
target/release/bco sweep run "$sweep" --jobs "${JOBS:-2}"
target/release/bco sweep report "$sweep"
