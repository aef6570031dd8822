#!/usr/bin/env bash
# The wheel where nothing else is. Builds it (tools/build_wheel.sh: auditwheel must find it
# manylinux_2_27 with no external library), then:
#
# 1. in a clean Debian 12 root filesystem (debootstrap --variant=minbase, plus python3 and
#    python3-venv: no Rust, no C compiler, no libhdf5, no clone of bco), as a non-root user
#    with a fresh venv, installs the wheel and its dependencies from a local wheel cache and
#    runs tools/wheel_checks.sh there: the CLI (envs, demos collect, train, report, sweep
#    submit --dry-run), README's and the Python guide's snippets, a user's own Gymnasium
#    env, bad input, and the timings (pip install, `bco --help`, `import bco`);
# 2. checks that the installed bco gives the numbers of the clone's build (progress.csv of
#    configs/mountaincar-demo.toml, every column but the wall time, byte for byte; the clone's
#    binary is $BCO_BIN, default target/debug/bco, built here if missing);
# 3. where a Slurm answers (tools/slurm-local.sh start; BCO_REQUIRE_SLURM=1 makes it a must),
#    a non-root user on this machine with the wheel in a venv submits
#    sweeps/mountaincar-small.toml and it must end equal, number for number, to the same
#    sweep run locally by the same installed bco;
# 4. builds the source distribution and pip-installs it in a venv outside the clone (Rust
#    present, the build requirements from the index), where its bco and HalfCheetah-v5 run.
#
#     tools/test_wheel.sh                 # build the wheel, then test it
#     BCO_WHEEL=dist/bco_rl-...whl tools/test_wheel.sh   # test a wheel built before
#
# Needs root (debootstrap, chroot, useradd), Debian's package mirror and PyPI. The root filesystem
# is kept in target/wheel-rootfs (made again when missing); what the checks write goes to
# target/wheel-test, the run folders of the comparisons included.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$PWD"

say() { echo "test_wheel: $*" >&2; }
fail() { say "FAILED: $*"; exit 1; }

if [[ "$(id -u)" != 0 ]]; then
  fail "needs root (debootstrap, chroot, useradd); CI runs it as root"
fi

start=$SECONDS
if [[ -z "${BCO_WHEEL:-}" ]]; then
  tools/build_wheel.sh
  BCO_WHEEL="$(ls dist/bco_rl-*.whl)"
fi
wheel="$(realpath "$BCO_WHEEL")"
say "wheel $wheel ($(du -h "$wheel" | cut -f1)), built in $((SECONDS - start)) s"

work="$root/target/wheel-test"
rm -rf "$work"
mkdir -p "$work"

# The wheel cache: the wheel and its dependencies for the root filesystem's Python (3.11, as
# Debian 12's), so that the install inside needs no network and is timed alone.
cache="$work/wheels"
python3 -m pip download --quiet --disable-pip-version-check --only-binary=:all: \
  --python-version 3.11 --dest "$cache" "$wheel"

# ---- 1. the clean root filesystem ---------------------------------------------------------
rootfs="$root/target/wheel-rootfs"
if [[ ! -f "$rootfs/.complete" ]]; then
  if ! command -v debootstrap >/dev/null; then
    say "installing debootstrap"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null
  fi
  t=$SECONDS
  rm -rf --one-file-system "$rootfs"  # never into a mount a killed debootstrap left
  say "debootstrap: Debian 12 minbase with python3, python3-venv"
  debootstrap --variant=minbase --include=python3,python3-venv bookworm "$rootfs" \
    http://deb.debian.org/debian >"$work/debootstrap.log" 2>&1 \
    || { tail -20 "$work/debootstrap.log"; fail "debootstrap"; }
  touch "$rootfs/.complete"
  say "root filesystem made in $((SECONDS - t)) s"
fi

mounted=()
cleanup() {
  local m
  for m in "${mounted[@]}"; do umount -l "$m" 2>/dev/null || true; done
}
trap cleanup EXIT
# Only /proc is mounted in: debootstrap made the device nodes a process needs in the root
# filesystem's own /dev, and nothing of the host's may be where an `rm -rf target` reaches.
if mountpoint -q "$rootfs/proc"; then umount -l "$rootfs/proc"; fi  # a killed run's
mount -t proc proc "$rootfs/proc" && mounted+=("$rootfs/proc")

# Nothing of a build toolchain or of bco may be there.
for tool in cargo rustc cc gcc clang zig cmake; do
  if chroot "$rootfs" /bin/sh -c "command -v $tool" >/dev/null 2>&1; then
    fail "the root filesystem has $tool"
  fi
done
if chroot "$rootfs" /bin/sh -c 'ls /usr/lib/x86_64-linux-gnu/libhdf5* /usr/lib/x86_64-linux-gnu/libmujoco*' >/dev/null 2>&1; then
  fail "the root filesystem has libhdf5 or libmujoco"
fi

# A fresh user and a fresh home each time; the inputs copied in (no clone: the checks script,
# a sweep file and the configs it names).
chroot "$rootfs" /bin/sh -c 'id bco >/dev/null 2>&1 || useradd --create-home --uid 4242 bco'
home="$rootfs/home/bco"
find "$home" -mindepth 1 -delete
inputs="$rootfs/opt/bco-test"
rm -rf "$inputs"
mkdir -p "$inputs/configs" "$inputs/sweeps"
cp -r "$cache" "$inputs/wheels"
cp tools/wheel_checks.sh "$inputs/"
cp configs/mountaincar-demo.toml configs/mountaincar-bc-demo.toml "$inputs/configs/"
cp sweeps/mountaincar-small.toml "$inputs/sweeps/"
chmod -R a+rX "$inputs"

say "checks inside the root filesystem, as user bco"
if ! chroot --userspec=4242:4242 "$rootfs" /usr/bin/env -i HOME=/home/bco USER=bco \
    PATH=/usr/local/bin:/usr/bin:/bin LANG=C.UTF-8 \
    /bin/bash /opt/bco-test/wheel_checks.sh "/opt/bco-test/wheels/$(basename "$wheel")" \
    2>&1 | tee "$work/checks.log"; then
  fail "the checks inside the root filesystem (their files: $home)"
fi
grep -q '^wheel_checks: all passed' "$work/checks.log" || fail "the checks did not finish"

# ---- 2. the same numbers as the clone's build ----------------------------------------------
bin="${BCO_BIN:-$root/target/debug/bco}"
if [[ ! -x "$bin" ]]; then
  say "building $bin"
  cargo build --locked -p bco-cli
fi
same="$work/same"
mkdir -p "$same"
(
  cd "$same"
  "$bin" demos collect --env MountainCar-v0 --expert scripted --epsilon 0.01 --episodes 30 \
    --seed 0 --out demos >/dev/null
  sed 's|^demos = .*|demos = "demos"|' "$root/configs/mountaincar-demo.toml" >demo.toml
  "$bin" run demo.toml --seed 0 --out clone >/dev/null
)
installed="$home/same/installed/progress.csv"
[[ -f "$installed" ]] || fail "the checks wrote no $installed"
python3 - "$same/clone/progress.csv" "$installed" <<'EOF'
import csv, sys
def rows(path):
    with open(path, newline="") as f:
        table = list(csv.reader(f))
    drop = table[0].index("seconds")
    return [[v for i, v in enumerate(r) if i != drop] for r in table]
clone, wheel = (rows(p) for p in sys.argv[1:])
if clone != wheel:
    sys.exit(f"progress.csv differs between the clone's bco and the wheel's:\n{clone}\n{wheel}")
print(f"test_wheel: the wheel's progress.csv equals the clone's ({len(clone) - 1} rows, "
      f"{len(clone[0])} columns besides seconds)")
EOF

# ---- an interpreter below 3.10 -------------------------------------------------------------
# Gymnasium 1.4 needs 3.10, so the wheel says Requires-Python >=3.10 (its abi3 tag is cp39);
# pip on 3.9 must refuse it, naming the versions. pip checks Requires-Python only with a real
# interpreter of that version (not with --python-version and a local file), so this takes a
# Python 3.9 of this machine (pyenv's or on PATH) where there is one.
py39=""
for p in "$(pyenv root 2>/dev/null || echo "$HOME/.pyenv")"/versions/3.9*/bin/python3.9 \
    "$(command -v python3.9 || true)"; do
  # (pyenv's shim on PATH answers only where 3.9 is its chosen version: run it to know)
  if [[ -x "$p" ]] && "$p" -c 'import ensurepip' 2>/dev/null; then py39="$p"; break; fi
done
if [[ -n "$py39" ]]; then
  rm -rf "$work/py39"
  "$py39" -m venv "$work/py39"
  # (--no-deps: pip 23 resolves the dependencies before the wheel's own Requires-Python)
  if "$work/py39/bin/pip" install --no-deps --disable-pip-version-check --no-index --find-links "$cache" \
      bco-rl >"$work/py39.log" 2>&1; then
    fail "pip installed the wheel on Python 3.9"
  fi
  grep -Eq "requires a different Python: 3\.9\.[0-9]+ not in '>=3\.10'" "$work/py39.log" \
    || { cat "$work/py39.log"; fail "pip on Python 3.9 did not say why it refuses the wheel"; }
  say "Python 3.9 ($py39): pip refuses the wheel, naming the versions"
else
  say "no Python 3.9 here: its refusal is not checked"
fi

# ---- 3. Slurm without root ----------------------------------------------------------------
if ! command -v sinfo >/dev/null || ! sinfo -h >/dev/null 2>&1; then
  if [[ "${BCO_REQUIRE_SLURM:-}" == 1 ]]; then
    fail "no Slurm answers (sinfo) and BCO_REQUIRE_SLURM=1: tools/slurm-local.sh start"
  fi
  say "no Slurm answers (sinfo): the non-root sweep is skipped"
else
  say "Slurm: a non-root user submits sweeps/mountaincar-small.toml with the wheel's bco"
  if ! /usr/bin/python3 -c 'import ensurepip' 2>/dev/null; then
    say "installing python3-venv (the system Python's venv, for the non-root user)"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv >/dev/null
  fi
  user=bco-wheel
  id "$user" >/dev/null 2>&1 || useradd --create-home "$user"
  uhome="$(getent passwd "$user" | cut -d: -f6)"
  udir="$uhome/slurm-test"
  rm -rf "$udir"
  install -d -o "$user" "$udir"
  cp -r "$cache" "$udir/wheels"
  mkdir -p "$udir/configs"
  cp configs/mountaincar-demo.toml "$udir/configs/"
  for r in local slurm; do
    sed "s|^root = .*|root = \"runs/$r\"|" sweeps/mountaincar-small.toml >"$udir/$r.toml"
  done
  chown -R "$user" "$udir"
  # The system's Python (Debian's python3 with python3-venv): a user's, not root's pyenv.
  runuser -u "$user" -- env -i HOME="$uhome" PATH=/usr/bin:/bin LANG=C.UTF-8 \
    /bin/bash -euo pipefail -c '
      cd "$HOME/slurm-test"
      /usr/bin/python3 -m venv venv
      venv/bin/pip install --quiet --no-index --find-links wheels bco-rl
      bco="$PWD/venv/bin/bco"
      "$bco" sweep submit slurm.toml --partition debug --time 00:20:00 --cpus 1 | tee submit.log
      grep -q "inputs: job" submit.log
      grep -q "exec .$bco. --threads 1 sweep task" runs/slurm/sweep/array.sbatch
      "$bco" sweep run local.toml --jobs 2 > local.log
      for _ in $(seq 1 240); do
        "$bco" sweep status slurm.toml > status.log 2>&1 || true
        if grep -q "8 done" status.log; then break; fi
        sleep 5
      done
      cat status.log
      grep -q "8 done" status.log
      "$bco" sweep report local.toml > /dev/null
      "$bco" sweep report slurm.toml > /dev/null
      cmp runs/local/results.csv runs/slurm/results.csv
    ' || fail "the non-root Slurm sweep (logs in $udir)"
  python3 - "$udir/runs/local" "$udir/runs/slurm" <<'EOF'
import csv, json, pathlib, sys
local, slurm = map(pathlib.Path, sys.argv[1:])
def rows(path):
    with open(path, newline="") as f:
        table = list(csv.reader(f))
    drop = table[0].index("seconds")
    return [[v for i, v in enumerate(r) if i != drop] for r in table]
runs = sorted(p.parent.relative_to(local) for p in local.rglob("progress.csv"))
if len(runs) != 8:
    sys.exit(f"expected the 8 runs of mountaincar-small, found {len(runs)}: {runs}")
for run in runs:
    a, b = rows(local / run / "progress.csv"), rows(slurm / run / "progress.csv")
    if a != b:
        sys.exit(f"{run}: progress.csv differs between the local and the Slurm sweep")
print(f"test_wheel: the Slurm sweep of a non-root user equals the local one ({len(runs)} runs)")
EOF
fi

# ---- 4. the source distribution -------------------------------------------------------------
# `maturin sdist`, then `pip install` of it in a venv outside the clone, as a user with Rust
# would (polars's and pydantic-core's source builds): pip takes its build requirements from
# the index (maturin, CMake for HDF5, which it compiles from source, and the mujoco wheel, whose
# libmujoco python/_bco_build.py links and carries into the built wheel). Built with cargo's
# dev profile into the clone's target/ (BCO_SDIST_PROFILE=release for the wheel's profile), so
# the dependencies the tests compiled are reused and the check stays a few minutes.
t=$SECONDS
sdist="$work/sdist"
rm -rf "$sdist"
mkdir -p "$sdist"
"$root/third_party/build-venv/bin/maturin" sdist --manifest-path crates/bco-py/Cargo.toml \
  --out "$sdist" >"$sdist/sdist.log" 2>&1 || { cat "$sdist/sdist.log"; fail "maturin sdist"; }
tarball="$(ls "$sdist"/bco_rl-*.tar.gz)"
tar tzf "$tarball" >"$sdist/files.txt"
grep -q '^bco_rl-[^/]*/python/_bco_build.py$' "$sdist/files.txt" \
  || fail "the source distribution lacks its build backend (python/_bco_build.py)"
python3 -m venv "$sdist/venv"
(
  cd "$sdist"  # outside the clone: no .cargo/config.toml, no third_party/
  env -u MUJOCO_DYNAMIC_LINK_DIR -u CMAKE CARGO_TARGET_DIR="$root/target" \
    MATURIN_PEP517_ARGS="--profile ${BCO_SDIST_PROFILE:-dev}" \
    venv/bin/pip install --disable-pip-version-check "$tarball" >install.log 2>&1
) || { tail -30 "$sdist/install.log"; fail "pip install of the source distribution"; }
site="$("$sdist/venv/bin/python" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')"
[[ -f "$site/bco_rl.libs/libmujoco.so.3.17.0" ]] || fail "the source build carries no libmujoco"
[[ ! -e "$site/_bco_build.py" ]] || fail "the build backend was installed with the package"
(
  cd "$sdist"
  venv/bin/bco envs >envs.txt
  grep -q 'HalfCheetah-v5' envs.txt || fail "the source build's bco envs lacks HalfCheetah-v5"
  venv/bin/python - <<'EOF'
import gymnasium as gym
import numpy as np
import bco

env = gym.make("bco/HalfCheetah-v5")
obs, _ = env.reset(seed=0)
obs, reward, *_ = env.step(np.zeros(6, np.float32))
assert obs.shape == (17,) and np.isfinite(reward), (obs, reward)
EOF
) || fail "the source build does not run (in $sdist)"
say "the source distribution ($(du -h "$tarball" | cut -f1)) pip-installs where Rust is, and runs ($((SECONDS - t)) s)"

say "ok in $((SECONDS - start)) s"
