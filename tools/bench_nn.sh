#!/usr/bin/env bash
# Side-by-side network speed: bco's MLP (training on the device BCO_DEVICE names, default the
# CPU; plain Rust for inference) against PyTorch on one CPU thread, in one run on one machine.
# Needs python3 with torch.
# Prints criterion's lines and PyTorch's; docs/benchmarks.md records the ratios.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo bench --locked -p bco-nn --bench nn -- --output-format bencher 2>/dev/null | grep -E "^test "
# WITH_TCH=1: the LibTorch backend too, on the libtorch inside the Python environment's torch.
if [ "${WITH_TCH:-}" = 1 ]; then
  OMP_NUM_THREADS=1 LIBTORCH_USE_PYTORCH=1 LIBTORCH_BYPASS_VERSION_CHECK=1 BCO_DEVICE=tch cargo bench --locked -p bco-nn --features tch \
    --bench nn -- --output-format bencher adam 2>/dev/null | grep -E "^test " | sed "s/^test /test tch: /"
fi
python3 tools/bench_torch.py --threads 1
