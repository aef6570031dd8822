#!/usr/bin/env bash
# Fingerprints of short runs of every learner and every expert trainer: one line per file,
# the SHA-256 of each run's progress.csv without its wall-time columns, of summary.json without
# its wall-time keys, and of every checkpoint file. Two builds whose arithmetic is the same
# print the same lines, so a change that should not move a number is checked with
#
#   tools/fingerprint.sh OLD_BCO runs/fp-old > old.txt
#   tools/fingerprint.sh target/release/bco runs/fp-new > new.txt
#   diff old.txt new.txt
#
# About 3 minutes on 2 cores. OUT is emptied first.
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: tools/fingerprint.sh BCO_BINARY OUT_DIR" >&2; exit 2; }
bco=$(realpath "$1")
root=$(realpath "$(dirname "$0")/..")
out=$2
rm -rf "$out"
mkdir -p "$out"
out=$(realpath "$out")
cd "$out"
export BCO_MUJOCO_MODELS="${BCO_MUJOCO_MODELS:-$root/third_party/mujoco/models}"
[ -d "$BCO_MUJOCO_MODELS" ] || unset BCO_MUJOCO_MODELS
log="$out/log.txt"
run() { "$bco" "$@" >>"$log" 2>&1 || { echo "failed: bco $*" >&2; tail -20 "$log" >&2; exit 1; }; }

run demos collect --env MountainCar-v0 --expert scripted --epsilon 0.01 --episodes 30 --seed 0 --out demos/mc
run demos collect --env CartPole-v1 --expert "$root/experts/cartpole-v1-ppo/policy.safetensors" --episodes 5 --seed 0 --out demos/cp
run demos collect --env Pendulum-v1 --expert "$root/experts/pendulum-v1-sac/policy.safetensors" --episodes 5 --seed 0 --out demos/pd

common=(--seed 3 --eval-episodes 5)
mc=(--env MountainCar-v0 --demos demos/mc --labeled 2 --expert scripted --expert-epsilon 0.01)
run train --algo bc "${mc[@]}" "${common[@]}" --out runs/bc
for algo in bco bco-star; do
  run train --algo "$algo" "${mc[@]}" --max-iterations 2 "${common[@]}" --out "runs/$algo"
done
for algo in gail gaifo ppo; do
  run train --algo "$algo" --env CartPole-v1 --demos demos/cp --labeled 5 --steps 4096 "${common[@]}" --out "runs/$algo"
done
run train --algo value-dice --env Pendulum-v1 --demos demos/pd --labeled 5 --steps 1500 "${common[@]}" --out runs/value-dice

run expert train --algo sac --env Pendulum-v1 --steps 1200 --seed 1 --learning-starts 200 --eval-freq 600 --eval-episodes 2 --checkpoint-freq 600 --log-interval 200 --out experts/sac
run expert train --algo dqn --env MountainCar-v0 --steps 3000 --seed 1 --learning-starts 500 --eval-freq 1500 --eval-episodes 2 --checkpoint-freq 1500 --log-interval 500 --out experts/dqn
run expert train --algo ppo --env CartPole-v1 --steps 4096 --seed 1 --eval-freq 2048 --eval-episodes 2 --checkpoint-freq 2048 --log-interval 1024 --out experts/ppo
if [ -n "${BCO_MUJOCO_MODELS:-}" ]; then
  run expert train --algo sac --env HalfCheetah-v5 --steps 400 --seed 1 --learning-starts 200 --eval-freq 400 --eval-episodes 1 --checkpoint-freq 400 --log-interval 100 --out experts/sac-cheetah
fi

# Wall-time columns and keys vary from run to run, and so do the bytes that only order or
# checksum them (the order of a safetensors header, an HDF5 file's timestamps and the digests
# of those files) and the TensorBoard event file's name (its creation time, in state.json);
# everything else must not.
python3 - "$out" <<'EOF'
import csv, hashlib, json, pathlib, re, struct, sys
root = pathlib.Path(sys.argv[1])
timed = lambda k: any(w in k for w in ("time", "wall", "second", "fps"))
digest = re.compile(r"^[0-9a-f]{64}$")
event_file = re.compile(r"^events\.out\.tfevents\.[0-9]+\.bco$")

def strip(v):
    if isinstance(v, dict):
        return {k: strip(x) for k, x in v.items() if not timed(k) and "sha256" not in k}
    if isinstance(v, list):
        return [strip(x) for x in v]
    if isinstance(v, str) and digest.match(v):
        return "<digest>"
    return "<event file>" if isinstance(v, str) and event_file.match(v) else v

def safetensors(path):
    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    data = raw[8 + n :]
    h = hashlib.sha256(json.dumps(strip(header.pop("__metadata__", {})), sort_keys=True).encode())
    for name in sorted(header):
        t = header[name]
        a, b = t["data_offsets"]
        h.update(f"{name}|{t['dtype']}|{t['shape']}|".encode())
        h.update(data[a:b])
    return h.hexdigest()[:16]

sha = lambda text: hashlib.sha256(text.encode()).hexdigest()[:16]
for run in sorted(p.parent for p in root.glob("*/*/progress.csv")):
    name = run.relative_to(root)
    rows = list(csv.reader(open(run / "progress.csv")))
    keep = [i for i, k in enumerate(rows[0]) if not timed(k)]
    print(sha("\n".join(",".join(r[i] for i in keep if i < len(r)) for r in rows)), name / "progress.csv")
    for f in sorted(run.rglob("*")):
        if not f.is_file():
            continue
        if f.suffix == ".safetensors":
            print(safetensors(f), f.relative_to(root))
        elif f.suffix == ".json":
            print(sha(json.dumps(strip(json.load(open(f))), sort_keys=True)), f.relative_to(root))
EOF
