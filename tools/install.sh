#!/usr/bin/env bash
# Install the `bco` command into PREFIX (default ~/.local), standalone:
#
#     PREFIX/bin/bco                          the CLI (cargo install --locked --path crates/bco-cli)
#     PREFIX/lib/libmujoco.so.3.17.0          the MuJoCo C library (+ the libmujoco.so link),
#                                             found through bco's rpath `$ORIGIN/../lib`
#     PREFIX/share/bco/mujoco/models/*.xml    the Gymnasium model XMLs (bco-envs' models_dir)
#
# so the installed bco needs nothing of this clone (tools/test_install.sh checks it).
#
#     tools/install.sh               # into ~/.local
#     tools/install.sh /opt/bco      # into /opt/bco
#
# The build goes to the workspace's target directory ($CARGO_TARGET_DIR, else target/), so an
# existing `cargo build --release -p bco-cli` is reused instead of compiling burn again.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
prefix="${1:-$HOME/.local}"
mkdir -p "$prefix"
prefix="$(cd "$prefix" && pwd)"
mujoco="$root/third_party/mujoco"

# Idempotent: does nothing when the library and the models are there.
"$root/tools/setup_mujoco.sh"

# From the root, so that .cargo/config.toml (MUJOCO_DYNAMIC_LINK_DIR) applies.
cd "$root"
# BCO_INSTALL_PROFILE=debug installs the unoptimised build (CI: it reuses what the tests built).
profile=()
if [[ "${BCO_INSTALL_PROFILE:-release}" == debug ]]; then profile=(--debug); fi
cargo install --locked --path crates/bco-cli --root "$prefix" "${profile[@]}" \
    --target-dir "${CARGO_TARGET_DIR:-$root/target}"

mkdir -p "$prefix/lib" "$prefix/share/bco/mujoco/models"
cp -Pf "$mujoco"/lib/libmujoco.so* "$prefix/lib/"
cp -f "$mujoco"/models/*.xml "$prefix/share/bco/mujoco/models/"

echo "bco installed: $prefix/bin/bco (libmujoco in $prefix/lib, models in $prefix/share/bco/mujoco/models)"
case ":$PATH:" in
    *":$prefix/bin:"*) ;;
    *) echo "note: $prefix/bin is not on PATH" ;;
esac
