#!/usr/bin/env bash
# The whole test suite, from a fresh machine: set-up, then every test of the workspace, the
# documentation site's strict build (tools/docs.sh), then the Python package's
# (tools/test_python.sh, whose test_tutorials.py runs the site's tutorials as written).
# Long learning checks (and the crash tests) are `#[ignore]`d here; `tools/test.sh --ignored`
# runs them too, then builds the wheel and tests it where nothing else is (tools/test_wheel.sh:
# a clean root filesystem and a local Slurm, as a non-root user; needs root), runs the Python
# package's tests on that wheel, and checks that an installed `bco` runs without the clone's
# libmujoco (tools/test_install.sh, on the debug build the tests made).
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
# The CLI `cargo test` builds (bco-cli's integration tests run it), for the site's CLI reference.
bco="${CARGO_TARGET_DIR:-$PWD/target}/debug/bco"
if [ "${1:-}" = "--ignored" ]; then
  cargo test --workspace --locked -- --include-ignored
  BCO_BIN="$bco" tools/docs.sh
  tools/test_wheel.sh
  BCO_WHEEL="$(ls dist/bco_rl-*.whl)" tools/test_python.sh
  BCO_INSTALL_PROFILE=debug exec tools/test_install.sh
fi
cargo test --workspace --locked
BCO_BIN="$bco" tools/docs.sh
# The Python package (crates/bco-py): built, installed into python3, and tested with pytest.
exec tools/test_python.sh
