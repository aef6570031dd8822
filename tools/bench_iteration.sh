#!/usr/bin/env bash
# BCO*'s iteration side by side (docs/benchmarks.md, "BCO*'s iteration"):
# `bco run configs/mountaincar-bench.toml --threads $THREADS` against
# tools/bench_bco_star_torch.py --threads $THREADS (PyTorch + Gymnasium) on the same 30
# demonstrations, alternated REPEATS times (default 3) in one run; prints each run's wall time
# and the medians' ratio. THREADS (default 1) is given to both sides: bco's rollouts and fits,
# torch's intra-op threads.
# bco's time is the whole command (loading the demonstrations, the run directory's
# checkpoints and datasets included); the Python script's is its loop (imports excluded).
# BCO=path/to/bco times another build (default target/release/bco, built here).
# SEMI_SUPERVISED=pseudo-labels|consistency|both times what an option of
# [bco_star.semi_supervised] adds instead: the same config with and without it, alternated.
set -euo pipefail
cd "$(dirname "$0")/.."
REPEATS=${REPEATS:-3}
THREADS=${THREADS:-1}
TARGET=${CARGO_TARGET_DIR:-target}
if [ -z "${BCO:-}" ]; then
  cargo build --release --locked -p bco-cli
  BCO=$TARGET/release/bco
fi
DIR=runs/bench-iteration
mkdir -p "$DIR"
if [ ! -f "$DIR/demos/data/main_data.hdf5" ]; then
  "$BCO" demos collect --env MountainCar-v0 --expert scripted --epsilon 0.01 \
    --episodes 30 --seed 0 --out "$DIR/demos"
fi
[ -f "$DIR/demos.npz" ] || "$BCO" demos convert "$DIR/demos" "$DIR/demos.npz"
# The normalization constants are measured once and cached: not part of the timing.
rm -rf "$DIR/warm" && "$BCO" run configs/mountaincar-bench.toml --threads 1 --out "$DIR/warm" >/dev/null
echo "machine: $(nproc) cores, $(uptime); THREADS=$THREADS"
median() { printf '%s\n' "$@" | sort -g | awk '{a[NR]=$1} END {print (NR%2 ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2)}'; }
if [ -n "${SEMI_SUPERVISED:-}" ]; then
  pseudo_labels='[bco_star.semi_supervised.pseudo_labels]\nconfidence = 0.95\n'
  consistency='[bco_star.semi_supervised.consistency]\nweight = 1.0\nnoise = 0.1\nperturb = "state"\n'
  case "$SEMI_SUPERVISED" in
    pseudo-labels) section=$pseudo_labels ;;
    consistency) section=$consistency ;;
    both) section="$pseudo_labels$consistency" ;;
    *) echo "SEMI_SUPERVISED=$SEMI_SUPERVISED: give pseudo-labels, consistency or both" >&2; exit 2 ;;
  esac
  { cat configs/mountaincar-bench.toml; printf '\n'; printf "$section"; } >"$DIR/$SEMI_SUPERVISED.toml"
  plain=() option=()
  for r in $(seq "$REPEATS"); do
    for side in plain option; do
      config=configs/mountaincar-bench.toml
      [ "$side" = option ] && config="$DIR/$SEMI_SUPERVISED.toml"
      rm -rf "$DIR/$side"
      t0=$(date +%s.%N)
      "$BCO" run "$config" --threads "$THREADS" --out "$DIR/$side" >/dev/null
      t=$(echo "$(date +%s.%N) - $t0" | bc)
      echo "run $r: $side $t s"
      if [ "$side" = plain ]; then plain+=("$t"); else option+=("$t"); fi
    done
  done
  a=$(median "${plain[@]}") b=$(median "${option[@]}")
  echo "median: plain BCO* $a s, with $SEMI_SUPERVISED $b s: $(echo "scale=3; $b / $a" | bc)x the time"
  if [ "$SEMI_SUPERVISED" != consistency ]; then
    echo "pseudo-labels joined per iteration: $(awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == "pseudo_labels") c = i; next } { printf "%s ", $c }' "$DIR/option/progress.csv")"
  fi
  exit 0
fi
bco_times=() torch_times=()
for r in $(seq "$REPEATS"); do
  rm -rf "$DIR/bco-run"
  t0=$(date +%s.%N)
  "$BCO" run configs/mountaincar-bench.toml --threads "$THREADS" --out "$DIR/bco-run" >/dev/null
  t=$(echo "$(date +%s.%N) - $t0" | bc)
  iters=$(tail -n +2 "$DIR/bco-run/progress.csv" | awk -F, '{printf "%s%.2f", (NR>1?" ":""), $NF}')
  echo "run $r: bco $t s (iterations: $iters)"
  bco_times+=("$t")
  t=$(python3 tools/bench_bco_star_torch.py --demos "$DIR/demos.npz" --threads "$THREADS" | tail -1 |
    python3 -c "import json,sys; d=json.load(sys.stdin); print(d['seconds'], ' '.join(f\"{r['seconds']:.2f}\" for r in d['iterations']))")
  echo "run $r: torch ${t%% *} s (iterations: ${t#* })"
  torch_times+=("${t%% *}")
done
b=$(median "${bco_times[@]}") p=$(median "${torch_times[@]}")
echo "median: bco $b s, PyTorch + Gymnasium $p s: $(echo "scale=2; $p / $b" | bc)x (goal >= 4x)"
echo "bco's numbers (progress.csv of the last run):"
cut -d, -f1,5,7,9,12,15 "$DIR/bco-run/progress.csv"
