#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for `bco sweep submit` and its tests
# (crates/bco-cli/tests/sweep.rs): Debian's slurm-wlm and munge, run as root, talking over
# loopback only (the node's address is 127.0.0.1).
#
#   tools/slurm-local.sh start    # installs slurm-wlm and munge if missing; idempotent
#   tools/slurm-local.sh status   # sinfo
#   tools/slurm-local.sh stop     # slurmd, slurmctld and munged, by their pid files
#
# The partition is `debug` (the default); the node has this machine's CPUs and memory
# (`slurmd -C`); no accounting (so `sacct` has nothing: `bco sweep status` reads squeue and
# the run folders). Logs: /var/log/slurm/.
set -euo pipefail
cmd=${1:-start}
conf=/etc/slurm/slurm.conf
need_root() {
  if [ "$(id -u)" != 0 ]; then
    echo "tools/slurm-local.sh: needs root (it runs munged, slurmctld and slurmd)" >&2
    exit 1
  fi
}
running() { # PIDFILE
  [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null
}

start() {
  need_root
  if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    echo "installing slurm-wlm and munge" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
  fi
  # munge: a key, then munged as the munge user.
  install -d -o munge -g munge -m 0700 /etc/munge /var/lib/munge /var/log/munge
  install -d -o munge -g munge -m 0755 /run/munge
  if [ ! -s /etc/munge/munge.key ]; then
    dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
  fi
  chown munge:munge /etc/munge/munge.key
  chmod 0400 /etc/munge/munge.key
  if ! running /run/munge/munged.pid; then
    rm -f /run/munge/munged.pid
    runuser -u munge -- /usr/sbin/munged
  fi

  # slurm.conf: this host as controller and only node, on 127.0.0.1.
  local host node
  host=$(hostname -s)
  node=$(slurmd -C 2>/dev/null | head -n 1)
  local cpus mem
  cpus=$(sed -n 's/.*CPUs=\([0-9]*\).*/\1/p' <<<"$node")
  mem=$(sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p' <<<"$node")
  cpus=${cpus:-$(nproc)}
  mem=${mem:-$(($(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024))}
  install -d /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm
  local new
  new=$(cat <<CONF
# Written by tools/slurm-local.sh: a one-node cluster on loopback.
ClusterName=bco-local
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
MpiDefault=none
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
# A cancelled task gets SIGTERM, then SIGKILL after this many seconds.
KillWait=5
MinJobAge=60
SchedulerParameters=bf_interval=1,sched_min_interval=100000
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
)
  local changed=0
  if [ ! -f "$conf" ] || [ "$(cat "$conf")" != "$new" ]; then
    printf '%s\n' "$new" >"$conf"
    changed=1
  fi
  if [ "$changed" = 1 ]; then
    # A new configuration: restart what runs with the old one.
    stop_slurm
  fi
  if ! running /run/slurmctld.pid; then
    slurmctld
  fi
  if ! running /run/slurmd.pid; then
    slurmd
  fi
  # Wait for the node to come up.
  local state=""
  for _ in $(seq 1 60); do
    state=$(sinfo -h -N -o %T 2>/dev/null | head -n 1 || true)
    case $state in
      idle* | mixed* | allocated*) echo "slurm-local: node $host up ($state; $cpus CPUs, $mem MB)"; return 0 ;;
      down* | drain*) scontrol update nodename="$host" state=resume 2>/dev/null || true ;;
    esac
    sleep 0.5
  done
  echo "slurm-local: the node did not come up (state: ${state:-unknown}); see /var/log/slurm/" >&2
  exit 1
}

stop_one() { # PIDFILE
  if running "$1"; then
    local pid
    pid=$(cat "$1")
    kill "$pid"
    for _ in $(seq 1 50); do
      kill -0 "$pid" 2>/dev/null || break
      sleep 0.1
    done
  fi
  rm -f "$1"
}
stop_slurm() {
  stop_one /run/slurmd.pid
  stop_one /run/slurmctld.pid
}

case $cmd in
  start) start ;;
  stop) need_root; stop_slurm; stop_one /run/munge/munged.pid; echo "slurm-local: stopped" ;;
  status) sinfo ;;
  *) echo "usage: tools/slurm-local.sh start|stop|status" >&2; exit 2 ;;
esac
