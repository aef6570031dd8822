#!/usr/bin/env bash
# Publish a trained expert: copy RUN/POLICY (default policy.safetensors) to experts/NAME/ and
# write its card (experts/NAME/README.md): env, algorithm, training steps, seed, the command,
# wall time, and the deterministic and noisy-expert returns over 50 episodes (`bco eval`).
#   tools/expert_card.sh NAME RUN_DIR "COMMAND THAT TRAINED IT" [POLICY_FILE]
# Noise: Gaussian with variance 0.04 for continuous actions (the paper's), epsilon 0.01 for
# discrete ones.
set -euo pipefail
cd "$(dirname "$0")/.."
name=$1 run=$2 command=$3 policy=${4:-policy.safetensors}
bco=./target/release/bco
[ -x "$bco" ] || cargo build --release --locked -p bco-cli >&2
out=experts/$name
mkdir -p "$out"
cp "$run/$policy" "$out/policy.safetensors"
env=$(python3 -c 'import sys,tomllib; print(tomllib.load(open(sys.argv[1],"rb"))["env"])' "$run/config.toml")
algo=$(python3 -c 'import sys,tomllib; print(tomllib.load(open(sys.argv[1],"rb"))["algo"])' "$run/config.toml")
seed=$(python3 -c 'import sys,tomllib; print(tomllib.load(open(sys.argv[1],"rb"))["seed"])' "$run/config.toml")
# The training steps behind the policy, from its metadata.
steps=$(python3 - "$out/policy.safetensors" <<'PY'
import json, struct, sys
b = open(sys.argv[1], "rb").read()
n = struct.unpack("<Q", b[:8])[0]
meta = json.loads(b[8:8 + n])["__metadata__"]
print(json.loads(meta["bco_nn"])["metadata"]["env_steps"])
PY
)
seconds=$(awk -F, -v s="$steps" 'NR==1{for(i=1;i<=NF;i++) if($i=="seconds") c=i} NR>1 && $1<=s {t=$c} END{printf "%.0f", t}' "$run/progress.csv")
if $bco envs | grep -E "^$env " | grep -q Discrete; then
  noise=(--epsilon 0.01); noise_text="epsilon-expert, epsilon 0.01"
else
  noise=(--noise-variance 0.04); noise_text="Gaussian action noise, variance 0.04 (the paper's)"
fi
det=$($bco eval --env "$env" --policy "$out/policy.safetensors" --episodes 50 --seed 1 --json)
noisy=$($bco eval --env "$env" --policy "$out/policy.safetensors" "${noise[@]}" --episodes 50 --seed 1 --json)
fmt() {
  python3 - "$1" <<'PY'
import json, sys
r = json.loads(sys.argv[1])["return"]
print("%.1f ± %.1f (min %.1f, max %.1f, %d steps)" % (r["mean"], r["std"], r["min"], r["max"], r["steps"]))
PY
}
cat >"$out/README.md" <<CARD
# $name: $algo expert for $env

| | |
|---|---|
| env | \`$env\` |
| algorithm | $algo (every setting: [config.toml](config.toml)) |
| training steps | $steps environment steps |
| seed | $seed |
| wall time | $seconds s ($(nproc) cores) |
| deterministic return, 50 episodes | $(fmt "$det") |
| noisy-expert return, 50 episodes | $(fmt "$noisy"): $noise_text |

Trained with

\`\`\`sh
$command
\`\`\`

Returns measured with \`bco eval --env $env --policy experts/$name/policy.safetensors --episodes
50 --seed 1\` (deterministic: the policy's mode) and the same with \`${noise[*]}\`.
\`policy.safetensors\` is a bco network file (\`bco demos collect --expert\` takes it; PyTorch's
\`safetensors.torch.load_file\` reads the weights).
CARD
cp "$run/config.toml" "$out/config.toml"
echo "$out: $(fmt "$det") deterministic; noisy $(fmt "$noisy")"
