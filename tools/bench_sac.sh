#!/usr/bin/env bash
# Side-by-side SAC training speed on HalfCheetah-v5: bco's SAC and Stable-Baselines3's (one torch
# thread), environment steps per second over the 2000 steps after learning_starts = 1000 (one
# gradient step of batch 256 per env step, networks 256-256). Alternates the two REPEATS times
# (default 3) and prints each timing, the medians and their ratio. Needs python3 with
# stable-baselines3 and gymnasium[mujoco] (pip install stable-baselines3==2.9.2).
set -euo pipefail
cd "$(dirname "$0")/.."
ENV=${ENV:-HalfCheetah-v5}
REPEATS=${REPEATS:-3}
cargo build --release --locked -p bco-cli >/dev/null 2>&1
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cat >"$tmp/bench.toml" <<TOML
algo = "sac"
env = "$ENV"
total_steps = 3000
eval_freq = 3000
eval_episodes = 1
log_interval = 1000
[sac]
learning_starts = 1000
TOML
bco_runs=()
sb3_runs=()
sb3f_runs=()
for i in $(seq "$REPEATS"); do
  rm -rf "$tmp/run"
  ./target/release/bco --threads 1 expert train --config "$tmp/bench.toml" --out "$tmp/run" >/dev/null 2>&1
  # Rows 2000 and 3000 cover the 2000 learning steps.
  s=$(awk -F, 'NR==1{for(i=1;i<=NF;i++) if($i=="steps_per_second") c=i} NR==3{a=$c} NR==4{b=$c}
    END{printf "%.1f", 2000/(1000/a+1000/b)}' "$tmp/run/progress.csv")
  echo "bco sac $ENV: $s steps/s"
  bco_runs+=("$s")
  s=$(python3 tools/bench_sac.py --env "$ENV" --learning-starts 1000 --steps 3000 2>/dev/null | awk '{print $(NF-1)}')
  echo "sb3 sac $ENV: $s steps/s"
  sb3_runs+=("$s")
  # SB3 with subnormals flushed too (bco flushes them in its gradient steps).
  s=$(python3 tools/bench_sac.py --env "$ENV" --learning-starts 1000 --steps 3000 --flush-denormal 2>/dev/null | awk '{print $(NF-1)}')
  echo "sb3 sac $ENV, torch.set_flush_denormal(True): $s steps/s"
  sb3f_runs+=("$s")
done
median() { printf '%s\n' "$@" | sort -g | awk '{v[NR]=$1} END{print (NR%2)?v[(NR+1)/2]:(v[NR/2]+v[NR/2+1])/2}'; }
b=$(median "${bco_runs[@]}")
p=$(median "${sb3_runs[@]}")
f=$(median "${sb3f_runs[@]}")
echo "median: bco $b, sb3 $p steps/s; ratio $(awk -v b="$b" -v p="$p" 'BEGIN{printf "%.2f", b/p}')x"
echo "median: sb3 with flushed subnormals $f steps/s; ratio $(awk -v b="$b" -v p="$f" 'BEGIN{printf "%.2f", b/p}')x"
