#!/usr/bin/env bash
# The whole test suite, from a fresh machine: set-up, then every test of the workspace.
# Long learning checks are `#[ignore]`d here; `tools/test.sh --ignored` runs them too.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
if [ "${1:-}" = "--ignored" ]; then
  exec cargo test --workspace --locked -- --include-ignored
fi
exec cargo test --workspace --locked
