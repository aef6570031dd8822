#!/usr/bin/env bash
# Side-by-side network speed: bco's MLP (burn flex for training, plain Rust for inference)
# against PyTorch on one CPU thread, in one run on one machine. Needs python3 with torch.
# Prints criterion's lines and PyTorch's; docs/benchmarks.md records the ratios.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo bench --locked -p bco --bench nn -- --output-format bencher 2>/dev/null | grep -E "^test "
python3 tools/bench_torch.py --threads 1
