#!/usr/bin/env bash
# README's main command: set-up, build, then a small real experiment on MountainCar-v0.
# For now (foundation issue) it measures the normalization constants and records expert
# demonstrations; the learning-core issue turns it into a BCO* run.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
cargo build --release --locked -p bco-cli
BCO=target/release/bco
OUT=${1:-runs/demo}
mkdir -p "$OUT"

echo "== the environment"
$BCO envs | grep -E "^(id|MountainCar-v0)"
echo
echo "== normalization constants (0 = random policy, 1 = expert), 500 episodes each"
$BCO eval --env MountainCar-v0 --policy random --episodes 500 --seed 1
$BCO eval --env MountainCar-v0 --policy scripted --epsilon 0.01 --episodes 500 --seed 1
echo
echo "== 30 demonstrations of the epsilon-expert (epsilon 0.01), as the paper"
$BCO demos collect --env MountainCar-v0 --expert scripted --epsilon 0.01 \
  --episodes 30 --seed 0 --out "$OUT/demos" --force
$BCO demos info "$OUT/demos"
