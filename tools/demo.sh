#!/usr/bin/env bash
# README's main command: set-up, build, then a small, real BCO* experiment on MountainCar-v0
# (minutes on 2 cores): 30 demonstrations of the epsilon-expert (epsilon 0.01), of which one
# keeps its actions; BCO* (configs/mountaincar-demo.toml) against BC on the same labeled
# demonstration (configs/mountaincar-bc-demo.toml), three seeds each, reported as mean ± std
# over the seeds with a plot. Run it again to resume / reuse the runs.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
cargo build --release --locked -p bco-cli
BCO=target/release/bco
mkdir -p runs/demo

echo "== normalization constants (0 = random policy, 1 = the epsilon-expert), 500 episodes each"
$BCO eval --env MountainCar-v0 --policy random --episodes 500 --seed 1
$BCO eval --env MountainCar-v0 --policy scripted --epsilon 0.01 --episodes 500 --seed 1
echo
echo "== 30 demonstrations of the epsilon-expert"
if [ ! -f runs/demo/demos/data/main_data.hdf5 ]; then
  $BCO demos collect --env MountainCar-v0 --expert scripted --epsilon 0.01 \
    --episodes 30 --seed 0 --out runs/demo/demos
fi
$BCO demos info runs/demo/demos
echo
echo "== BC on the one labeled demonstration, seeds 0, 1, 2"
$BCO run configs/mountaincar-bc-demo.toml --seeds 0-2 --out runs/demo/bc
echo
echo "== BCO* from the same labeled demonstration and the 29 observation-only ones, seeds 0, 1, 2"
$BCO run configs/mountaincar-demo.toml --seeds 0-2 --out runs/demo/bco-star
echo
echo "== normalized reward per iteration (mean ± std over the seeds), BCO* next to BC"
$BCO report runs/demo/bco-star-seed{0,1,2} runs/demo/bc-seed{0,1,2} \
  --csv runs/demo/results.csv --plot runs/demo/normalized-reward.svg
