#!/usr/bin/env bash
# The Python package's tests: build and install `bco` (crates/bco-py, distribution bco-rl)
# into this Python, then run pytest on crates/bco-py/tests. tools/test.sh runs it after the
# Rust tests.
#
#     tools/test_python.sh [PYTEST ARGS...]
#
# The package is built with cargo's dev profile (BCO_PY_PROFILE=release for an optimised
# one): it reuses the dependencies `cargo test` compiled, so only bco's own crates build again.
# The tests compare with the CLI at target/debug/bco, built here with the `python` feature
# ($BCO_BIN to choose another).
#
# BCO_WHEEL=dist/bco_rl-...whl tests that wheel instead (tools/build_wheel.sh; tools/test.sh
# --ignored does so): it is installed in place of a build, and the CLI the tests compare with
# is its `bco` command, unless $BCO_BIN says otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { echo "test_python: $*" >&2; }

if ! command -v python3 >/dev/null 2>&1; then
  if [ "${CI:-}" = "true" ]; then say "python3 is missing in CI"; exit 1; fi
  say "no python3: the Python package's tests are skipped"; exit 0
fi
if ! python3 -c "import pytest, hypothesis, imageio, mujoco, pygame, moviepy, stable_baselines3, tensorboard, tbparse" >/dev/null 2>&1; then
  say "installing tools/requirements-python.txt"
  python3 -m pip install --quiet --disable-pip-version-check -r tools/requirements-python.txt
fi
if [ -n "${BCO_WHEEL:-}" ]; then
  say "installing $BCO_WHEEL"
  # (not --force-reinstall: that would reinstall its dependencies too, past the pinned ones)
  python3 -m pip uninstall --quiet --yes bco-rl >/dev/null 2>&1 || true
  python3 -m pip install --quiet --disable-pip-version-check "$BCO_WHEEL"
  if [ -z "${BCO_BIN:-}" ]; then
    BCO_BIN="$(python3 -c 'import sysconfig; print(sysconfig.get_path("scripts"))')/bco"
    export BCO_BIN
  fi
else
  profile="${BCO_PY_PROFILE:-dev}"
  say "building and installing the package (cargo profile $profile)"
  MATURIN_PEP517_ARGS="--profile $profile" \
    python3 -m pip install --quiet --disable-pip-version-check ./crates/bco-py
fi
if [ -z "${BCO_BIN:-}" ]; then
  # The CLI with Python envs (`--env py:MODULE:ID`, test_own_env.py): `cargo test` built the
  # rest, so only bco-cli and bco-gym compile here.
  say "building the CLI with the python feature"
  cargo build --locked -p bco-cli --features python
  export BCO_BIN="${CARGO_TARGET_DIR:-$PWD/target}/debug/bco"
fi
# From the tests' folder, so that `import bco` is the installed package, not the source tree.
cd crates/bco-py/tests
exec python3 -m pytest -q -p no:cacheprovider "$@" .
