#!/usr/bin/env bash
# Side-by-side PPO training speed: bco's PPO and Stable-Baselines3's (one torch thread), both
# with SB3's defaults (n_steps 2048, batch 64, 10 epochs, 64-64 tanh), environment steps per
# second over a whole run of STEPS (default 20480: 10 iterations), on CartPole-v1 and
# HalfCheetah-v5, alternated REPEATS times (default 3); prints each, the medians and ratios.
# Needs python3 with stable-baselines3 (pip install stable-baselines3==2.9.2).
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${STEPS:-20480}
REPEATS=${REPEATS:-3}
cargo build --release --locked -p bco-cli >/dev/null 2>&1
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
median() { printf '%s\n' "$@" | sort -g | awk '{v[NR]=$1} END{print (NR%2)?v[(NR+1)/2]:(v[NR/2]+v[NR/2+1])/2}'; }
for env in CartPole-v1 HalfCheetah-v5; do
  cat >"$tmp/bench.toml" <<TOML
algo = "ppo"
env = "$env"
total_steps = $STEPS
eval_freq = $((STEPS * 100))
eval_episodes = 1
checkpoint_freq = $((STEPS * 100))
log_interval = $STEPS
TOML
  b=() p=()
  for i in $(seq "$REPEATS"); do
    rm -rf "$tmp/run"
    start=$(date +%s.%N)
    ./target/release/bco --threads 1 expert train --config "$tmp/bench.toml" --out "$tmp/run" >/dev/null 2>&1
    end=$(date +%s.%N)
    # Wall time of the command, evaluation and set-up included.
    s=$(awk -v n="$STEPS" -v a="$start" -v e="$end" 'BEGIN{printf "%.1f", n/(e-a)}')
    echo "bco ppo $env: $s steps/s"
    b+=("$s")
    s=$(python3 tools/bench_ppo.py --env "$env" --steps "$STEPS" 2>/dev/null | awk '{print $(NF-1)}')
    echo "sb3 ppo $env: $s steps/s"
    p+=("$s")
  done
  mb=$(median "${b[@]}") mp=$(median "${p[@]}")
  echo "median $env: bco $mb, sb3 $mp steps/s; ratio $(awk -v b="$mb" -v p="$mp" 'BEGIN{printf "%.2f", b/p}')x"
done
