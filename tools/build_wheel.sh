#!/usr/bin/env bash
# Build the wheel of bco (distribution bco-rl: the Python package `bco` and the `bco` command)
# into dist/, ready for `pip install dist/bco_rl-*.whl` on any x86_64 Linux with glibc 2.27+:
#
#     tools/build_wheel.sh            # dist/bco_rl-VERSION-cp39-abi3-manylinux_2_27_x86_64.whl
#     tools/build_wheel.sh --sdist    # also dist/bco_rl-VERSION.tar.gz
#
# 1. maturin builds the extension (release) with Zig as C compiler and linker against glibc
#    2.27's symbols (`--zig --compatibility manylinux_2_27`). 2.27 is the oldest this wheel can
#    honestly claim: the MuJoCo 3.17.0 library it carries needs GLIBC_2.27 itself. HDF5 and
#    zlib are compiled from source into the extension (bco-demos' hdf5 `static` feature).
# 2. auditwheel repair grafts libmujoco.so.3.17.0 (from third_party/mujoco, the `mujoco`
#    wheel's copy) into bco_rl.libs/ and points the extension's rpath at it; auditwheel show
#    then must name manylinux_2_27 with no external library.
#
# Needs cargo, the pinned build tools (tools/setup.sh puts them in third_party/build-venv) and
# third_party/mujoco (tools/setup_mujoco.sh); no root, no system C library but glibc's.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$PWD"

say() { echo "build_wheel: $*" >&2; }

tools/setup_mujoco.sh >/dev/null
venv="$root/third_party/build-venv"
if ! cmp -s tools/requirements-build.txt "$venv/requirements-build.txt" 2>/dev/null; then
  say "the build tools are missing or stale: run tools/setup.sh"
  exit 1
fi
export PATH="$venv/bin:$PATH"

policy=manylinux_2_27
raw="$root/target/wheels/raw"
rm -rf "$raw"
mkdir -p dist
say "maturin build (release, Zig, $policy)"
maturin build --release --locked --zig --compatibility "$policy" --auditwheel skip \
  --manifest-path crates/bco-py/Cargo.toml --out "$raw"
wheel="$(ls "$raw"/bco_rl-*.whl)"

say "auditwheel repair: bundle libmujoco"
rm -f dist/bco_rl-*.whl
auditwheel repair --plat "${policy}_x86_64" --wheel-dir dist "$wheel"
out="$(ls dist/bco_rl-*.whl)"
show="$(auditwheel show "$out")"
echo "$show"
# The verdict, in auditwheel's words (its lines folded back into one): the policy named, and no
# external library beyond the system's (glibc's, which the policy allows).
verdict="$(tr -s ' \n' ' ' <<<"$show")"
if ! grep -q "consistent with the following platform tag: \"${policy}_x86_64\"" <<<"$verdict"; then
  say "auditwheel does not find $out consistent with $policy"; exit 1
fi
if grep -q "requires additional external shared libraries" <<<"$verdict"; then
  say "$out needs external shared libraries (see above)"; exit 1
fi
python3 -m zipfile -l "$out" | grep -q "bco_rl.libs/libmujoco-.*\.so\.3\.17\.0" \
  || { say "$out does not carry libmujoco"; exit 1; }

if [[ "${1:-}" == "--sdist" ]]; then
  rm -f dist/bco_rl-*.tar.gz
  maturin sdist --manifest-path crates/bco-py/Cargo.toml --out dist
fi
ls -l dist/
