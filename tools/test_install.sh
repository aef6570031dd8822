#!/usr/bin/env bash
# Check that an installed `bco` does not depend on the clone's MuJoCo copy: install into a
# temporary prefix with tools/install.sh (reusing the workspace's release build, see there),
# check with ldd that libmujoco resolves inside PREFIX/lib, then move the clone's
# third_party/mujoco (library and models) away and run an evaluation of HalfCheetah-v5 with the
# installed binary. A trap puts third_party/mujoco back on any exit; should the script be killed
# with SIGKILL, restore it by hand from third_party/mujoco.moved-by-test_install.
#
#     tools/test_install.sh
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
mujoco="$root/third_party/mujoco"
parked="$root/third_party/mujoco.moved-by-test_install"
prefix="$(mktemp -d "${TMPDIR:-/tmp}/bco-install.XXXXXX")"
prefix="$(cd "$prefix" && pwd -P)"
moved=0

cleanup() {
    if [[ $moved == 1 ]]; then
        mv "$parked" "$mujoco"
    fi
    rm -rf "$prefix"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM HUP

if [[ -e "$parked" ]]; then
    echo "test_install: $parked exists (a killed earlier run?): move it back to $mujoco first" >&2
    exit 1
fi

"$root/tools/install.sh" "$prefix"
bin="$prefix/bin/bco"
readelf -d "$bin" | grep -i runpath

# Where the dynamic loader finds libmujoco for the installed binary: must be PREFIX/lib.
check_resolves_in_prefix() {
    local lib
    lib="$(ldd "$bin" | awk '$1 ~ /^libmujoco/ { print $3 }')"
    echo "ldd: libmujoco => $lib"
    if [[ -z "$lib" || "$(realpath "$lib")" != "$prefix/lib/"* ]]; then
        echo "test_install: libmujoco does not resolve inside $prefix/lib" >&2
        ldd "$bin" >&2
        exit 1
    fi
}
check_resolves_in_prefix

# Without the clone's copy (kept away for the few seconds of the evaluation only: builds and
# tests of this clone running meanwhile would miss it).
mv "$mujoco" "$parked"
moved=1
check_resolves_in_prefix
(cd "$prefix" && "$bin" eval --env HalfCheetah-v5 --policy random --episodes 2 --seed 1)
mv "$parked" "$mujoco"
moved=0

echo "test_install: ok (installed bco runs HalfCheetah-v5 without $mujoco)"
