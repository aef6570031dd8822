#!/usr/bin/env bash
# Tutorial: watching runs in TensorBoard (docs/tutorials/tensorboard.md); CI runs it with
# tensorboard installed (tools/requirements-python.txt). PORT picks the server's port.
set -euo pipefail
port="${PORT:-6006}"

# --8<-- [start:run]
bco demos collect --env MountainCar-v0 --expert scripted --epsilon 0.01 --episodes 30 \
    --seed 0 --out demos/mountaincar
bco train --algo bco-star --env MountainCar-v0 --demos demos/mountaincar --labeled 1 \
    --expert scripted --expert-epsilon 0.01 --max-iterations 2 --eval-episodes 100 \
    --seed 0 --out runs/tb-star
ls runs/tb-star/tb
# --8<-- [end:run]

# --8<-- [start:serve]
tensorboard --logdir runs --host 127.0.0.1 --port "$port" &
# --8<-- [end:serve]
server=$!
trap 'kill $server 2>/dev/null || true' EXIT
for _ in $(seq 120); do
  if python3 -c "import sys, urllib.request; urllib.request.urlopen(sys.argv[1], timeout=2)" \
      "http://127.0.0.1:$port/data/plugin/scalars/tags" >/dev/null 2>&1; then
    break
  fi
  sleep 1
done
# --8<-- [start:tags]
python3 -c "import json, sys, urllib.request; tags = json.load(urllib.request.urlopen(sys.argv[1]))
print(sorted(tags['tb-star/tb']))" "http://127.0.0.1:$port/data/plugin/scalars/tags"
# --8<-- [end:tags]
kill "$server"

# --8<-- [start:old]
rm -r runs/tb-star/tb                   # a run without event files (or written before them)
bco report --tensorboard runs/tb-star   # draws them from its progress.csv
ls runs/tb-star/tb
# --8<-- [end:old]
