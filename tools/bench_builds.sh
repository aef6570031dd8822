#!/usr/bin/env bash
# One build of bco against another on the workloads of docs/benchmarks.md's summary, side by
# side in one run: BCO*'s iteration (MountainCar-v0, configs/mountaincar-bench.toml: rollouts
# and MLP fits), Value-DICE's update (HalfCheetah-v5 sizes), SAC and PPO expert training, and
# rollout collection. Each workload runs with one build then the other, REPEATS times
# (default 3), alternated (the first build of a pair changes each round); prints each workload's median seconds and NEW's speed relative to
# OLD (above 1: NEW is faster). One thread each (THREADS to change it); WORKLOADS="bco-star
# value-dice" runs some of them.
#
#   tools/bench_builds.sh OLD_BCO NEW_BCO     # e.g. a copy of target/release/bco made before a change
#
# About 5 minutes on 2 cores with REPEATS=3.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -eq 2 ] || { echo "usage: tools/bench_builds.sh OLD_BCO NEW_BCO" >&2; exit 2; }
old=$(realpath "$1") new=$(realpath "$2")
REPEATS=${REPEATS:-3}
THREADS=${THREADS:-1}
export BCO_MUJOCO_MODELS="${BCO_MUJOCO_MODELS:-$PWD/third_party/mujoco/models}"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

"$new" --threads 2 demos collect --env MountainCar-v0 --expert scripted --epsilon 0.01 \
  --episodes 30 --seed 0 --out "$tmp/mc" >/dev/null
"$new" --threads 2 demos collect --env HalfCheetah-v5 \
  --expert experts/halfcheetah-v5-sac/policy.safetensors --noise-variance 0.04 \
  --episodes 4 --seed 0 --out "$tmp/hc" >/dev/null
sed "s|^demos = .*|demos = \"$tmp/mc\"|" configs/mountaincar-bench.toml >"$tmp/star.toml"
cat >"$tmp/vd.toml" <<TOML
algo = "value-dice"
env = "HalfCheetah-v5"
demos = "$tmp/hc"
labeled = 4
seed = 0
[normalization]
expert = "demos"
episodes = 1
[value_dice]
total_steps = 300
random_steps = 100
start_training_steps = 100
steps_per_iteration = 100
updates_per_step = 5
eval_episodes = 1
TOML
# The normalization constants are measured once and cached: not part of the timings.
export BCO_CACHE_DIR=$tmp/cache
"$new" --threads 1 run "$tmp/star.toml" --out "$tmp/warm" >/dev/null 2>&1
"$new" --threads 1 run "$tmp/vd.toml" --out "$tmp/warm-vd" >/dev/null 2>&1

read -r -a workloads <<<"${WORKLOADS:-bco-star value-dice sac ppo rollouts}"
work() { # work BINARY WORKLOAD
  local b=$1 out=$tmp/out
  rm -rf "$out"
  case $2 in
    bco-star) "$b" --threads "$THREADS" run "$tmp/star.toml" --out "$out" ;;
    value-dice) "$b" --threads "$THREADS" run "$tmp/vd.toml" --out "$out" ;;
    sac) "$b" --threads "$THREADS" expert train --algo sac --env HalfCheetah-v5 --steps 1100 \
      --learning-starts 100 --eval-freq 100000 --checkpoint-freq 100000 --out "$out" ;;
    ppo) "$b" --threads "$THREADS" expert train --algo ppo --env CartPole-v1 --steps 40960 \
      --eval-freq 1000000 --checkpoint-freq 1000000 --out "$out" ;;
    rollouts) "$b" bench --envs MountainCar-v0 --steps 1000000 --rollout-episodes 20000 \
      --rollout-threads "$THREADS" --repeats 1 ;;
  esac >/dev/null 2>&1
}
declare -A times
for r in $(seq "$REPEATS"); do
  for w in "${workloads[@]}"; do
    # Each round the other build goes first: a drift in the machine's speed falls on both.
    sides="old new"; [ $((r % 2)) = 0 ] && sides="new old"
    for side in $sides; do
      bin=$old; [ $side = new ] && bin=$new
      s=$(date +%s.%N); work "$bin" "$w"; e=$(date +%s.%N)
      times[$w.$side]+="$(echo "$e - $s" | bc) "
    done
  done
  echo "round $r of $REPEATS done" >&2
done
median() { tr ' ' '\n' | grep . | sort -g | awk '{v[NR]=$1} END{print (NR%2)?v[(NR+1)/2]:(v[NR/2]+v[NR/2+1])/2}'; }
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs); THREADS=$THREADS, $REPEATS rounds"
printf '%-11s %9s %9s %8s  %s\n' workload old_s new_s new/old "every run (old; new)"
for w in "${workloads[@]}"; do
  o=$(echo "${times[$w.old]}" | median) n=$(echo "${times[$w.new]}" | median)
  printf '%-11s %9.2f %9.2f %7.3fx  %s; %s\n' "$w" "$o" "$n" "$(echo "$o / $n" | bc -l)" \
    "$(printf '%.2f ' ${times[$w.old]})" "$(printf '%.2f ' ${times[$w.new]})"
done
