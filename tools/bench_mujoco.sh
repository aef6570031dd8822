#!/usr/bin/env bash
# Side-by-side MuJoCo speed, in one run on one machine: bco's HalfCheetah-v5 and Ant-v5 steps/s
# against Gymnasium's `gym.make` envs and against a bare loop of `mj_step` (frame_skip 5, the
# raw MuJoCo cost of one env step), then bco's rollout collection on HalfCheetah-v5 with 1 and
# 2 threads. Prints the ratios that docs/benchmarks.md records. Needs python3 with gymnasium
# and mujoco (tools/requirements-mujoco.txt) and tools/setup_mujoco.sh's files.
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${STEPS:-300000}
PY_STEPS=${PY_STEPS:-50000}
EPISODES=${EPISODES:-100}
ENVS=HalfCheetah-v5,Ant-v5
cargo build --release --locked -p bco-cli >&2
out=$(mktemp)
"${CARGO_TARGET_DIR:-target}"/release/bco bench --envs "$ENVS" --steps "$STEPS" \
  --rollout-env HalfCheetah-v5 --rollout-episodes "$EPISODES" --repeats 5 | tee -a "$out"
python3 tools/bench_gymnasium.py --envs "$ENVS" --steps "$PY_STEPS" 2>/dev/null | tee -a "$out"
python3 - "$out" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
step = {(r["impl"], r["env"]): r["steps_per_s"] for r in rows if r["bench"] == "env_step"}
print()
print("| env | bco steps/s | Gymnasium steps/s | bco / Gymnasium | bare mj_step steps/s | bco time over bare |")
print("|---|---:|---:|---:|---:|---:|")
for (impl, env), v in step.items():
    if impl != "bco":
        continue
    g = step.get(("gymnasium", env))
    b = step.get(("bare_mj_step", env))
    print(f"| {env} | {v:,.0f} | {g:,.0f} | {v / g:.2f}x | {b:,.0f} | {100 * (b / v - 1):+.1f}% |")
roll = {r["threads"]: r["steps_per_s"] for r in rows if r["bench"] == "rollouts"}  # medians
if 1 in roll and 2 in roll:
    print()
    print(f"rollouts (HalfCheetah-v5, random policy): 1 thread {roll[1]:,.0f} steps/s, "
          f"2 threads {roll[2]:,.0f} steps/s, speed-up {roll[2] / roll[1]:.2f}x")
PY
rm -f "$out"
