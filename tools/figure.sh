#!/usr/bin/env bash
# The paper's figure 1 for one env (Robertson & Walter 2020): BCO* with the paper's settings
# (configs/ENV-paper.toml) from K labeled demonstrations, for several K, over several seeds,
# next to BC on the same K labeled demonstrations and on all 30. Ends with the table of
# normalized reward (mean ± std over the seeds) and writes OUT/results.csv,
# OUT/normalized-reward.svg (against iterations) and OUT/normalized-reward-steps.svg (against
# environment steps).
#
#   mountaincar: 30 demonstrations of the scripted expert as an epsilon-expert (epsilon 0.01),
#                500 evaluation episodes (section 5.1);
#   halfcheetah, ant: 30 demonstrations of experts/ENV-v5-sac with Gaussian action noise of
#                variance 0.04, 50 evaluation episodes, 50-epoch retraining (section 5.2).
#
#   tools/figure.sh mountaincar                  # K = 1 2 5, seeds 0-4 (the paper's five)
#   KS=1 SEEDS=0-2 ITERATIONS=5 tools/figure.sh ant
#
# ITERATIONS overrides the config's max_iterations. Every run resumes: run it again after an
# interruption (with the same settings). THREADS (default: all cores) bounds the runs side by
# side.
set -euo pipefail
cd "$(dirname "$0")/.."
ENV_NAME=${1:?usage: tools/figure.sh mountaincar|halfcheetah|ant}
case $ENV_NAME in
  mountaincar)
    ENV_ID=MountainCar-v0
    expert=(--expert scripted --epsilon 0.01)
    normalization=$'expert = "scripted"\nepsilon = 0.01\nepisodes = 500'
    eval_episodes=500
    title="$ENV_ID: BCO* and BC, 30 demonstrations of the epsilon-expert (epsilon 0.01)" ;;
  halfcheetah | ant)
    ENV_ID=$([ "$ENV_NAME" = ant ] && echo Ant-v5 || echo HalfCheetah-v5)
    expert=(--expert "experts/$ENV_NAME-v5-sac/policy.safetensors" --noise-variance 0.04)
    normalization=$'expert = "demos"\nepisodes = 50'
    eval_episodes=50
    title="$ENV_ID: BCO* and BC, 30 demonstrations of the noisy SAC expert (variance 0.04)" ;;
  *) echo "unknown env $ENV_NAME: use mountaincar, halfcheetah or ant" >&2; exit 2 ;;
esac
KS=${KS:-"1 2 5"}
SEEDS=${SEEDS:-0-4}
ITERATIONS=${ITERATIONS:-}
OUT=${OUT:-runs/figures/$ENV_NAME}
THREADS=${THREADS:-}
cargo build --release --locked -p bco-cli >/dev/null 2>&1 || cargo build --release --locked -p bco-cli
BCO=target/release/bco
threads=()
[ -n "$THREADS" ] && threads=(--threads "$THREADS")
mkdir -p "$OUT/configs"

if [ ! -f "$OUT/demos/data/main_data.hdf5" ]; then
  $BCO demos collect --env "$ENV_ID" "${expert[@]}" --episodes 30 --seed 0 --out "$OUT/demos"
fi

star() { # NAME K
  local iterations=()
  [ -n "$ITERATIONS" ] && iterations=(-e "s|^max_iterations = .*|max_iterations = $ITERATIONS|")
  sed -e "s|^demos = .*|demos = \"$OUT/demos\"|" -e "s|^labeled = .*|labeled = $2|" \
    "${iterations[@]}" "configs/$ENV_NAME-paper.toml" >"$OUT/configs/$1.toml"
}
bc() { # NAME K
  cat >"$OUT/configs/$1.toml" <<TOML
# BC on $2 labeled demonstrations, with the paper's network and evaluation (tools/figure.sh).
algo = "bc"
env = "$ENV_ID"
demos = "$OUT/demos"
demonstrations = 30
labeled = $2
seed = 0

[normalization]
$normalization
seed = 1

[bc]
eval_episodes = $eval_episodes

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
  star "bco-star-k$k" "$k"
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
$BCO report "${runs[@]}" --csv "$OUT/results.csv" --plot "$OUT/normalized-reward.svg" --title "$title"
$BCO report "${runs[@]}" --plot "$OUT/normalized-reward-steps.svg" --x env-steps \
  --title "$ENV_ID: BCO* against environment interactions" >/dev/null
echo "wrote $OUT/normalized-reward-steps.svg"
