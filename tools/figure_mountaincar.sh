#!/usr/bin/env bash
# The paper's MountainCar figure (Robertson & Walter 2020, figure 1 and section 5.1): BCO* with
# the paper's settings (configs/mountaincar-paper.toml: 30 demonstrations of the epsilon-expert,
# epsilon 0.01, 25 rollouts per iteration, 500 evaluation episodes, MLP 300-200, 30%
# validation) from K labeled demonstrations, for several K, over several seeds, next to BC on
# the same K labeled demonstrations and BC on all 30. Ends with the table of normalized reward
# (mean ± std over the seeds) and writes OUT/results.csv, OUT/normalized-reward.svg (against
# iterations) and OUT/normalized-reward-steps.svg (against environment steps).
#
#   tools/figure_mountaincar.sh                  # K = 1 2 5, seeds 0-4 (the paper's five)
#   KS="1 2" SEEDS=0-2 tools/figure_mountaincar.sh
#
# Every run resumes: run it again after an interruption. THREADS (default: all cores) bounds
# the runs side by side.
set -euo pipefail
cd "$(dirname "$0")/.."
KS=${KS:-"1 2 5"}
SEEDS=${SEEDS:-0-4}
OUT=${OUT:-runs/figures/mountaincar}
THREADS=${THREADS:-}
cargo build --release --locked -p bco-cli >/dev/null 2>&1 || cargo build --release --locked -p bco-cli
BCO=target/release/bco
threads=()
[ -n "$THREADS" ] && threads=(--threads "$THREADS")
mkdir -p "$OUT/configs"

if [ ! -f "$OUT/demos/data/main_data.hdf5" ]; then
  $BCO demos collect --env MountainCar-v0 --expert scripted --epsilon 0.01 \
    --episodes 30 --seed 0 --out "$OUT/demos"
fi

# One config per experiment: the paper's, with this K and these demonstrations.
paper() { # NAME K
  sed -e "s|^demos = .*|demos = \"$OUT/demos\"|" -e "s|^labeled = .*|labeled = $2|" \
    configs/mountaincar-paper.toml >"$OUT/configs/$1.toml"
}
bc() { # NAME K
  cat >"$OUT/configs/$1.toml" <<TOML
# BC on $2 labeled demonstrations, with the paper's network and evaluation (tools/figure_mountaincar.sh).
algo = "bc"
env = "MountainCar-v0"
demos = "$OUT/demos"
demonstrations = 30
labeled = $2
seed = 0

[normalization]
expert = "scripted"
epsilon = 0.01
episodes = 500
seed = 1

[bc]
eval_episodes = 500

[bc.policy_net]
hidden = [300, 200]
learning_rate = 0.001
batch_size = 128
validation_fraction = 0.3
max_epochs = 5000
patience = 50
TOML
}

runs=()
seed_dirs() { # NAME
  local seeds
  if [[ $SEEDS == *-* ]]; then seeds=$(seq "${SEEDS%-*}" "${SEEDS#*-}"); else seeds=${SEEDS//,/ }; fi
  for s in $seeds; do
    runs+=("$OUT/$1-seed$s")
  done
}
for k in $KS; do
  paper "bco-star-k$k" "$k"
  echo "== BCO* from K=$k labeled demonstrations, seeds $SEEDS"
  $BCO "${threads[@]}" run "$OUT/configs/bco-star-k$k.toml" --seeds "$SEEDS" --out "$OUT/bco-star-k$k"
  seed_dirs "bco-star-k$k"
done
for k in $KS 30; do
  bc "bc-k$k" "$k"
  echo "== BC on K=$k labeled demonstrations, seeds $SEEDS"
  $BCO "${threads[@]}" run "$OUT/configs/bc-k$k.toml" --seeds "$SEEDS" --out "$OUT/bc-k$k"
  seed_dirs "bc-k$k"
done

echo "== normalized reward (mean ± std over the seeds)"
$BCO report "${runs[@]}" --csv "$OUT/results.csv" --plot "$OUT/normalized-reward.svg" \
  --title "MountainCar-v0: BCO* and BC, 30 demonstrations of the epsilon-expert (epsilon 0.01)"
$BCO report "${runs[@]}" --plot "$OUT/normalized-reward-steps.svg" --x env-steps \
  --title "MountainCar-v0: BCO* against environment interactions" >/dev/null
echo "wrote $OUT/normalized-reward-steps.svg"
