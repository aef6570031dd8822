#!/usr/bin/env bash
# Side-by-side Value-DICE gradient steps on HalfCheetah-v5's sizes: bco's `value-dice` and a
# PyTorch port of the authors' update (tools/bench_value_dice.py), updates per second, each on
# one thread and on two. bco's figure comes from a short run: 100 environment steps an
# iteration with 5 updates each (the authors' setting), batch 256, 256-256 networks;
# iterations 2-4's updates over their seconds in progress.csv (each iteration's 100 env steps
# and one 1000-step evaluation episode are counted in, about 1% of it). Alternates the
# variants REPEATS times (default 3) and prints each timing, the medians and the ratios.
# Then, in the same rounds, the limit that the update's matrix products set by themselves:
# bco's list of them (benches/value_dice_bound.rs) timed alone through the gemm crate (one
# thread, and two side by side) and through PyTorch's MKL (one thread, two): what 3x the port
# would need against what an update that did nothing but its products would give.
# Needs python3 with torch, and the demonstrations of sweeps/comparison-halfcheetah.toml
# (made here if missing).
set -euo pipefail
cd "$(dirname "$0")/.."
REPEATS=${REPEATS:-3}
cargo build --release --locked -p bco-cli >/dev/null 2>&1
bound=$(cargo bench --locked -p bco --bench value_dice_bound --no-run 2>&1 |
  grep -o 'target/release/deps/value_dice_bound-[0-9a-f]*' | tail -1)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$bound" --list >"$tmp/products.txt"
demos=$tmp/demos
./target/release/bco --threads 1 demos collect --env HalfCheetah-v5 \
  --expert experts/halfcheetah-v5-sac/policy.safetensors --noise-variance 0.04 \
  --episodes 15 --seed 0 --out "$demos" >/dev/null 2>&1
cat >"$tmp/bench.toml" <<TOML
algo = "value-dice"
env = "HalfCheetah-v5"
demos = "$demos"
labeled = 15
seed = 0
[normalization]
expert = "demos"
episodes = 1
[value_dice]
total_steps = 500
random_steps = 100
start_training_steps = 100
steps_per_iteration = 100
updates_per_step = 5
eval_episodes = 1
TOML
bco() {
  rm -rf "$tmp/run"
  ./target/release/bco --threads "$1" run "$tmp/bench.toml" --out "$tmp/run" >/dev/null 2>&1
  # Rows of iterations 2-4: updates over seconds.
  awk -F, 'NR==1{for(i=1;i<=NF;i++){if($i=="updates")u=i; if($i=="seconds")s=i}}
    NR>=4&&NR<=6{n+=$u; t+=$s} END{printf "%.1f", n/t}' "$tmp/run/progress.csv"
}
torch_vd() {
  python3 tools/bench_value_dice.py --steps 300 --threads "$1" 2>/dev/null | awk '{print $(NF-1)}'
}
mkl_products() {
  python3 tools/bench_value_dice.py --products "$tmp/products.txt" --steps 100 --threads "$1" \
    2>/dev/null | awk '{print $(NF-1)}'
}
variants=("bco 1" "bco 2" "torch 1" "torch 2")
limits=("gemm 1" "gemm 2" "mkl 1" "mkl 2")
declare -A runs
for i in $(seq "$REPEATS"); do
  for v in "${variants[@]}"; do
    read -r who threads <<<"$v"
    case $who in
      bco) s=$(bco "$threads") ;;
      torch) s=$(torch_vd "$threads") ;;
    esac
    echo "$who value-dice, $threads thread(s): $s updates/s"
    runs[$v]="${runs[$v]:-} $s"
  done
  # The products alone: gemm on one thread and on two side by side (one call), then MKL.
  g=$("$bound" --rounds 1 | awk -F'[:(]' '/limit/{split($2, w, " "); print w[1]}')
  read -r g1 g2 <<<"$(echo $g)"
  m1=$(mkl_products 1)
  m2=$(mkl_products 2)
  echo "products alone: gemm $g1 / $g2, MKL $m1 / $m2 updates/s on 1 / 2 threads"
  runs[gemm 1]="${runs[gemm 1]:-} $g1"
  runs[gemm 2]="${runs[gemm 2]:-} $g2"
  runs[mkl 1]="${runs[mkl 1]:-} $m1"
  runs[mkl 2]="${runs[mkl 2]:-} $m2"
done
median() { printf '%s\n' $@ | sort -g | awk '{v[NR]=$1} END{print (NR%2)?v[(NR+1)/2]:(v[NR/2]+v[NR/2+1])/2}'; }
declare -A med
for v in "${variants[@]}"; do
  med[$v]=$(median ${runs[$v]})
  echo "median $v thread(s): ${med[$v]} updates/s"
done
for v in "${limits[@]}"; do
  med[$v]=$(median ${runs[$v]})
done
ratio() { awk -v b="$1" -v p="$2" 'BEGIN{printf "%.2f", b/p}'; }
echo "bco / torch, 1 thread each: $(ratio "${med[bco 1]}" "${med[torch 1]}")x"
echo "bco / torch, 2 threads each: $(ratio "${med[bco 2]}" "${med[torch 2]}")x"
for t in 1 2; do
  echo "$t thread(s): 3x the port would be $(awk -v p="${med[torch $t]}" 'BEGIN{printf "%.1f", 3*p}')" \
    "updates/s; the update's products alone reach ${med[gemm $t]} (gemm) and ${med[mkl $t]} (MKL):" \
    "$(ratio "${med[gemm $t]}" "${med[torch $t]}")x and $(ratio "${med[mkl $t]}" "${med[torch $t]}")x the port"
done
