#!/usr/bin/env bash
# Side-by-side environment speed: bco's envs and Gymnasium's `gym.make` envs, in one run on
# one machine, then bco's rollout collection on 1 and 2 threads. Prints the ratios that
# docs/benchmarks.md records. Needs python3 with gymnasium (tools/requirements-fixtures.txt).
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${STEPS:-2000000}
PY_STEPS=${PY_STEPS:-200000}
cargo build --release --locked -p bco-cli >&2
out=$(mktemp)
"${CARGO_TARGET_DIR:-target}"/release/bco bench --steps "$STEPS" | tee -a "$out"
python3 tools/bench_gymnasium.py --steps "$PY_STEPS" | tee -a "$out"
python3 - "$out" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
step = {(r["impl"], r["env"]): r["steps_per_s"] for r in rows if r.get("bench", "env_step") == "env_step"}
print()
print("| env | bco steps/s | Gymnasium steps/s | ratio |")
print("|---|---:|---:|---:|")
for (impl, env), v in step.items():
    if impl == "bco" and ("gymnasium", env) in step:
        g = step[("gymnasium", env)]
        print(f"| {env} | {v:,.0f} | {g:,.0f} | {v / g:.0f}x |")
roll = {r["threads"]: r["steps_per_s"] for r in rows if r.get("bench") == "rollouts"}  # medians
if 1 in roll and 2 in roll:
    print()
    print(f"rollouts (MountainCar-v0, random policy): 1 thread {roll[1]:,.0f} steps/s, "
          f"2 threads {roll[2]:,.0f} steps/s, speed-up {roll[2] / roll[1]:.2f}x")
PY
rm -f "$out"
