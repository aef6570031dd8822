#!/usr/bin/env bash
# Fetch the MuJoCo C library 3.17.0 and Gymnasium 1.4.0's MuJoCo model XMLs into
# third_party/mujoco/ (git-ignored), for the `mujoco` feature (bco-envs; on by default in the
# CLI, so `cargo test --workspace` needs it). tools/setup.sh runs this.
#
#     tools/setup_mujoco.sh            # idempotent: does nothing when everything is present
#     tools/setup_mujoco.sh --python   # also `pip install -r tools/requirements-mujoco.txt`
#                                      # (the Python side, for tools/record_mujoco_fixtures.py)
#
# Both come from PyPI wheels (no GitHub download): the `mujoco` wheel ships
# `mujoco/libmujoco.so.3.17.0` and the C headers under `mujoco/include/`; the `gymnasium`
# wheel ships the XMLs under `gymnasium/envs/mujoco/assets/`. The result:
#
#     third_party/mujoco/lib/libmujoco.so.3.17.0   (+ libmujoco.so -> libmujoco.so.3.17.0)
#     third_party/mujoco/include/mujoco/*.h
#     third_party/mujoco/models/{half_cheetah,ant,hopper,walker2d_v5}.xml
#
# .cargo/config.toml points MUJOCO_DYNAMIC_LINK_DIR (read by mujoco-rs's build script) at
# third_party/mujoco/lib, and crates/bco-envs/build.rs adds it as an rpath, so neither
# LD_LIBRARY_PATH nor any other variable is needed afterwards.
set -euo pipefail

MUJOCO_VERSION=3.17.0
GYMNASIUM_VERSION=1.4.0
MODELS=(half_cheetah.xml ant.xml hopper.xml walker2d_v5.xml)

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
dest="$root/third_party/mujoco"
python="${PYTHON:-python3}"

have_all() {
    [[ -f "$dest/lib/libmujoco.so.$MUJOCO_VERSION" && -L "$dest/lib/libmujoco.so" \
        && -f "$dest/include/mujoco/mujoco.h" ]] || return 1
    for m in "${MODELS[@]}"; do [[ -f "$dest/models/$m" ]] || return 1; done
}

if have_all; then
    echo "MuJoCo $MUJOCO_VERSION and the Gymnasium $GYMNASIUM_VERSION models are in $dest"
else
    tmp="$(mktemp -d)"
    trap 'rm -rf "$tmp"' EXIT
    "$python" -m pip download --quiet --no-deps --only-binary=:all: \
        "mujoco==$MUJOCO_VERSION" "gymnasium==$GYMNASIUM_VERSION" -d "$tmp"
    mj_wheel="$(ls "$tmp"/mujoco-"$MUJOCO_VERSION"-*.whl)"
    gym_wheel="$(ls "$tmp"/gymnasium-"$GYMNASIUM_VERSION"-*.whl)"

    # A wheel is a zip; unpack with Python so that `unzip` is not needed.
    "$python" - "$mj_wheel" "$gym_wheel" "$tmp/x" "${MODELS[@]}" <<'EOF'
import sys, zipfile
mj, gym, out, *models = sys.argv[1:]
with zipfile.ZipFile(mj) as z:
    names = [n for n in z.namelist()
             if n.startswith("mujoco/include/mujoco/") or n.startswith("mujoco/libmujoco.so")]
    z.extractall(out, names)
with zipfile.ZipFile(gym) as z:
    z.extractall(out, ["gymnasium/envs/mujoco/assets/" + m for m in models])
EOF
    mkdir -p "$dest/lib" "$dest/include" "$dest/models"
    cp "$tmp/x/mujoco/libmujoco.so.$MUJOCO_VERSION" "$dest/lib/"
    ln -sfn "libmujoco.so.$MUJOCO_VERSION" "$dest/lib/libmujoco.so"
    rm -rf "$dest/include/mujoco"
    cp -r "$tmp/x/mujoco/include/mujoco" "$dest/include/"
    for m in "${MODELS[@]}"; do
        cp "$tmp/x/gymnasium/envs/mujoco/assets/$m" "$dest/models/"
    done
    have_all
    echo "installed MuJoCo $MUJOCO_VERSION and the Gymnasium $GYMNASIUM_VERSION models in $dest"
fi

if [[ "${1:-}" == "--python" ]]; then
    "$python" -m pip install --quiet -r "$root/tools/requirements-mujoco.txt"
fi
