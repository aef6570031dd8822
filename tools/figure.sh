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
#                variance 0.04 (NOISE_VARIANCE; 0 for the noiseless expert of the paper's
#                figure 2, left), 50 evaluation episodes, 50-epoch retraining (section 5.2).
#
#   tools/figure.sh mountaincar                  # K = 1 2 5, seeds 0-4 (the paper's five)
#   KS=1 SEEDS=0-2 ITERATIONS=5 tools/figure.sh ant
#
# ITERATIONS overrides the config's max_iterations. Every run resumes: run it again after an
# interruption (with the same settings), or with a larger ITERATIONS to take finished BCO* runs
# further. THREADS (default: all cores) bounds the runs side by
# side.
#
# BASELINES adds the paper's comparisons (section 5), over the same seeds, to the table and
# plots; any of:
#   bco         BCO (Torabi et al.) with as many random-policy interactions as BCO* may take in
#               all its iterations (BCO_STEPS; default 50,000 on MountainCar, more than any
#               BCO* run there took, and ITERATIONS (10) x 25 rollouts x 1000 steps on
#               HalfCheetah and Ant);
#   gail, gaifo GAIL on the 30 demonstrations with their actions, GAIfO on their observations,
#               10^6 environment steps each (the budget the paper gives them);
#   value-dice  Value-DICE on 3 (Ant) or 15 (HalfCheetah) labeled demonstrations, as the paper
#               (continuous actions only; about 2 hours a run here).
#   BASELINES="bco gail gaifo" SEEDS=0-2 tools/figure.sh halfcheetah
#
# POLICY_EPOCHS=N trains every policy (BC's, BCO*'s, BCO's) for N epochs on all its samples,
# without a validation split, as the paper does (5000 epochs); by default a policy trains with
# early stopping on a 30% validation split (patience 50), which on MountainCar keeps BC from
# few demonstrations well below what the fixed 5000 epochs reach (docs/results/mountaincar).
# Use another OUT for it: the runs' configs differ.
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
    NOISE_VARIANCE=${NOISE_VARIANCE:-0.04}
    expert=(--expert "experts/$ENV_NAME-v5-sac/policy.safetensors" --noise-variance "$NOISE_VARIANCE")
    normalization=$'expert = "demos"\nepisodes = 50'
    eval_episodes=50
    if [ "$NOISE_VARIANCE" = 0 ]; then
      title="$ENV_ID: BCO* and BC, 30 demonstrations of the SAC expert without noise"
    else
      title="$ENV_ID: BCO* and BC, 30 demonstrations of the noisy SAC expert (variance $NOISE_VARIANCE)"
    fi ;;
  *) echo "unknown env $ENV_NAME: use mountaincar, halfcheetah or ant" >&2; exit 2 ;;
esac
KS=${KS:-"1 2 5"}
SEEDS=${SEEDS:-0-4}
ITERATIONS=${ITERATIONS:-}
# Another noise is another set of demonstrations: its own folder.
if [ "${NOISE_VARIANCE:-0.04}" = 0.04 ]; then default_out=runs/figures/$ENV_NAME; else default_out=runs/figures/$ENV_NAME-noise$NOISE_VARIANCE; fi
OUT=${OUT:-$default_out}
THREADS=${THREADS:-}
BASELINES=${BASELINES:-}
POLICY_EPOCHS=${POLICY_EPOCHS:-}
# BCO*'s most: its iterations x 25 rollouts x the episode limit (MountainCar's runs stop on
# their patience well before 20 iterations: 50,000 is more than any of them took).
if [ "$ENV_NAME" = mountaincar ]; then bco_steps=50000; else bco_steps=$((${ITERATIONS:-10} * 25 * 1000)); fi
BCO_STEPS=${BCO_STEPS:-$bco_steps}
cargo build --release --locked -p bco-cli >/dev/null 2>&1 || cargo build --release --locked -p bco-cli
BCO=target/release/bco
threads=()
[ -n "$THREADS" ] && threads=(--threads "$THREADS")
mkdir -p "$OUT/configs"

if [ ! -f "$OUT/demos/data/main_data.hdf5" ]; then
  $BCO demos collect --env "$ENV_ID" "${expert[@]}" --episodes 30 --seed 0 --out "$OUT/demos"
fi

# The paper's settings shared by every generated config.
preamble() { # ALGO LABELED
  cat <<TOML
# $1 on $ENV_ID, the paper's settings (tools/figure.sh).
algo = "$1"
env = "$ENV_ID"
demos = "$OUT/demos"
demonstrations = 30
labeled = $2
seed = 0

[normalization]
$normalization
seed = 1
TOML
}
net() { # SECTION [policy]
  local validation=0.3 epochs=5000
  if [ "${2:-}" = policy ] && [ -n "$POLICY_EPOCHS" ]; then validation=0.0 epochs=$POLICY_EPOCHS; fi
  cat <<TOML

[$1]
hidden = [300, 200]
learning_rate = 0.001
batch_size = 128
validation_fraction = $validation
max_epochs = $epochs
patience = 50
TOML
}
star() { # NAME K
  local iterations=()
  [ -n "$ITERATIONS" ] && iterations=(-e "s|^max_iterations = .*|max_iterations = $ITERATIONS|")
  local policy=()
  [ -n "$POLICY_EPOCHS" ] && policy=(-e "/^\[bco_star.policy_net\]/,/^\[/{s|^validation_fraction = .*|validation_fraction = 0.0|;s|^max_epochs = .*|max_epochs = $POLICY_EPOCHS|}")
  sed -e "s|^demos = .*|demos = \"$OUT/demos\"|" -e "s|^labeled = .*|labeled = $2|" \
    "${iterations[@]}" "${policy[@]}" "configs/$ENV_NAME-paper.toml" >"$OUT/configs/$1.toml"
}
bc() { # NAME K
  { preamble bc "$2"
    printf '\n[bc]\neval_episodes = %s\n' "$eval_episodes"
    net bc.policy_net policy; } >"$OUT/configs/$1.toml"
}

# A baseline's run name: BCO's carries its budget, which follows ITERATIONS.
baseline_name() { # BASELINE
  if [ "$1" = bco ]; then echo "bco-pre$BCO_STEPS"; else echo "$1"; fi
}
baseline() { # BASELINE: writes its config
  local cfg="$OUT/configs/$(baseline_name "$1").toml"
  case $1 in
    bco)
      { preamble bco 0
        printf '\n[bco]\npre_demo_steps = %s\neval_episodes = %s\n' "$BCO_STEPS" "$eval_episodes"
        net bco.policy_net policy
        net bco.inverse_net; } >"$cfg" ;;
    gail | gaifo)
      { preamble "$1" "$([ "$1" = gail ] && echo 30 || echo 0)"
        printf '\n[%s]\ntotal_steps = 1000000\neval_episodes = %s\n' "$1" "$eval_episodes"; } >"$cfg" ;;
    value-dice)
      local k
      case $ENV_NAME in
        ant) k=3 ;;
        halfcheetah) k=15 ;;
        *) echo "value-dice needs continuous actions: not a baseline for $ENV_NAME" >&2; exit 2 ;;
      esac
      { preamble value-dice "$k"
        printf '\n[value_dice]\neval_episodes = %s\n' "$eval_episodes"; } >"$cfg" ;;
    *) echo "unknown baseline $1: use bco, gail, gaifo or value-dice" >&2; exit 2 ;;
  esac
}
# Every config first, so that a bad BASELINES fails before hours of runs.
for b in $BASELINES; do baseline "$b"; done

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

for b in $BASELINES; do
  name=$(baseline_name "$b")
  echo "== baseline $name, seeds $SEEDS"
  $BCO "${threads[@]}" run "$OUT/configs/$name.toml" --seeds "$SEEDS" --out "$OUT/$name"
  seed_dirs "$name"
done

echo "== normalized reward (mean ± std over the seeds)"
$BCO report "${runs[@]}" --csv "$OUT/results.csv" --plot "$OUT/normalized-reward.svg" --title "$title"
$BCO report "${runs[@]}" --plot "$OUT/normalized-reward-steps.svg" --x env-steps \
  --title "$ENV_ID: BCO* against environment interactions" >/dev/null
echo "wrote $OUT/normalized-reward-steps.svg"
