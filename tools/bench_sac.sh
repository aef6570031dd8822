#!/usr/bin/env bash
# Side-by-side SAC training speed on HalfCheetah-v5: bco's SAC and Stable-Baselines3's,
# environment steps per second over the 2000 steps after learning_starts = 1000 (one gradient
# step of batch 256 per env step, networks 256-256), each on one thread and on two (bco: the
# twin critics on two threads; SB3: torch.set_num_threads(2)). Alternates the variants REPEATS
# times (default 3) and prints each timing, the medians and the ratios. FLUSH=1 adds SB3 with
# torch.set_flush_denormal(True) (bco flushes subnormals in its gradient steps). Needs python3
# with stable-baselines3 and gymnasium[mujoco] (pip install stable-baselines3==2.9.2).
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
bco() {
  rm -rf "$tmp/run"
  ./target/release/bco --threads "$1" expert train --config "$tmp/bench.toml" --out "$tmp/run" >/dev/null 2>&1
  # Rows 2000 and 3000 cover the 2000 learning steps.
  awk -F, 'NR==1{for(i=1;i<=NF;i++) if($i=="steps_per_second") c=i} NR==3{a=$c} NR==4{b=$c}
    END{printf "%.1f", 2000/(1000/a+1000/b)}' "$tmp/run/progress.csv"
}
sb3() {
  python3 tools/bench_sac.py --env "$ENV" --learning-starts 1000 --steps 3000 "$@" 2>/dev/null | awk '{print $(NF-1)}'
}
variants=("bco 1" "bco 2" "sb3 1" "sb3 2")
[ "${FLUSH:-}" = 1 ] && variants+=("sb3-flush 1")
declare -A runs
for i in $(seq "$REPEATS"); do
  for v in "${variants[@]}"; do
    read -r who threads <<<"$v"
    case $who in
      bco) s=$(bco "$threads") ;;
      sb3) s=$(sb3 --threads "$threads") ;;
      sb3-flush) s=$(sb3 --threads "$threads" --flush-denormal) ;;
    esac
    echo "$who sac $ENV, $threads thread(s): $s steps/s"
    runs[$v]="${runs[$v]:-} $s"
  done
done
median() { printf '%s\n' $@ | sort -g | awk '{v[NR]=$1} END{print (NR%2)?v[(NR+1)/2]:(v[NR/2]+v[NR/2+1])/2}'; }
declare -A med
for v in "${variants[@]}"; do
  med[$v]=$(median ${runs[$v]})
  echo "median $v thread(s): ${med[$v]} steps/s"
done
ratio() { awk -v b="$1" -v p="$2" 'BEGIN{printf "%.2f", b/p}'; }
sb3_best=$(printf '%s\n' "${med[sb3 1]}" "${med[sb3 2]}" | sort -g | tail -1)
echo "bco / sb3, 1 thread each: $(ratio "${med[bco 1]}" "${med[sb3 1]}")x"
echo "bco / sb3, 2 threads each: $(ratio "${med[bco 2]}" "${med[sb3 2]}")x"
echo "bco on 2 threads / sb3 at its best ($sb3_best): $(ratio "${med[bco 2]}" "$sb3_best")x"
