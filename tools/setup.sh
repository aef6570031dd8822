#!/usr/bin/env bash
# Install what bco needs to build and test on a fresh Debian machine: the build tools of
# tools/requirements-build.txt in third_party/build-venv (CMake for HDF5, which the build
# compiles from source; maturin, Zig, auditwheel and patchelf for the wheel), the MuJoCo C
# library and models (tools/setup_mujoco.sh, from PyPI wheels; the CLI's default `mujoco`
# feature links it) and, for the Python interop and fixture tools, the pinned Python packages.
# Safe to run again: it skips what is already there.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { echo "setup: $*" >&2; }

# The build tools, pinned, in a venv of their own (no root; .cargo/config.toml points the
# cmake crate at its cmake). Reinstalled when the pins change.
venv=third_party/build-venv
if ! cmp -s tools/requirements-build.txt "$venv/requirements-build.txt" 2>/dev/null; then
  say "installing tools/requirements-build.txt into $venv"
  rm -rf "$venv"
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    -r tools/requirements-build.txt
  cp tools/requirements-build.txt "$venv/requirements-build.txt"
fi

# Debian packages, as root (sudo otherwise); the package lists are updated once.
apt_updated=""
apt_install() {
  local SUDO=""
  if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
  if [ -z "$apt_updated" ]; then $SUDO apt-get update -qq; apt_updated=1; fi
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "$@" >/dev/null
}

# The CLI's `python` feature (Gymnasium envs in Python, `--env py:MODULE:ID`; tools/test_python.sh
# builds it) links libpython: Debian's python3 has it only with python3-dev.
if command -v python3 >/dev/null 2>&1 && ! python3 -c 'import os, sysconfig as s; exit(not os.path.exists(os.path.join(s.get_config_var("LIBDIR"), s.get_config_var("LDLIBRARY"))))' 2>/dev/null; then
  say "installing python3-dev (libpython, for the CLI's python feature)"
  apt_install python3-dev
fi

# The Python tests draw MuJoCo frames off-screen in software (MUJOCO_GL=osmesa;
# crates/bco-py/tests/test_render.py): Mesa's OSMesa library.
if command -v dpkg-query >/dev/null 2>&1 \
    && [ "$(dpkg-query -W -f='${Status}' libosmesa6 2>/dev/null)" != "install ok installed" ]; then
  say "installing libosmesa6 (off-screen OpenGL, for the MuJoCo rendering tests)"
  apt_install libosmesa6
fi

# TensorBoard's page of a run, drawn by headless Chromium (crates/bco-py/tests/test_tensorboard.py).
if command -v dpkg-query >/dev/null 2>&1 \
    && [ "$(dpkg-query -W -f='${Status}' chromium 2>/dev/null)" != "install ok installed" ]; then
  say "installing chromium (headless, for the TensorBoard page test)"
  apt_install chromium
fi

# libmujoco.so and the model XMLs into third_party/mujoco/ (needs only `pip download`).
tools/setup_mujoco.sh

# Python is optional: without it the interop tests skip with a message. In CI it must work.
if command -v python3 >/dev/null 2>&1; then
  # The probe checks everything the interop tests import (Minari needs Pillow and jax too).
  if ! python3 tools/minari_interop.py probe --collector >/dev/null 2>&1; then
    say "installing the Python packages of tools/requirements-interop.txt"
    if ! python3 -m pip install --quiet --disable-pip-version-check -r tools/requirements-interop.txt; then
      if [ "${CI:-}" = "true" ]; then
        say "pip install failed in CI"; exit 1
      fi
      say "pip install failed: the Minari interop tests will be skipped"
    fi
  fi
elif [ "${CI:-}" = "true" ]; then
  say "python3 is missing in CI: the Minari interop tests need it"; exit 1
fi
