#!/usr/bin/env bash
# A one-node SLURM cluster in a state directory, for `make test-slurm` (tests/slurm/test-slurm.sh).
#
#   tests/slurm/cluster.sh install        Debian's slurmctld, slurmd, slurm-client and munge (as root)
#   tests/slurm/cluster.sh start STATE    munged, slurmctld, slurmd with everything under STATE
#   tests/slurm/cluster.sh stop STATE     stop the three daemons (by the pids in STATE) and wait for them
#   tests/slurm/cluster.sh env STATE      the environment the SLURM commands need, to eval
#
# Everything lives in STATE (munge key and socket, spool, logs, pid files) but the config itself,
# /etc/slurm/slurm.conf: the executor's job step strips SLURM_CONF from the environment of the srun
# it calls, so srun reads the default path.  start refuses to replace a slurm.conf it did not write,
# stop removes it.  What a Debian 12 SLURM 22.05
# needs without systemd or accounting: munged started as the munge user, then slurmctld, then
# slurmd; AccountingStorageType=accounting_storage/none, ProctrackType=proctrack/linuxproc,
# TaskPlugin=task/none (no cgroups), MinJobAge=300 so that squeue still lists a finished job when
# the executor asks, and a jobcomp/filetxt record of every finished job for the test to check.
set -euo pipefail

PACKAGES=(slurmctld slurmd slurm-client munge)
MARK="# The one-node test cluster of rest2rest's make test-slurm"

die() { echo "cluster.sh: $*" >&2; exit 1; }

install() {
  local missing=()
  for cmd in munged slurmctld slurmd sbatch squeue; do
    command -v "$cmd" >/dev/null || missing+=("$cmd")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  [ "$(id -u)" -eq 0 ] || die "missing ${missing[*]}: install ${PACKAGES[*]} (Debian) as root"
  # The packages' scripts start their daemons where they can; a policy-rc.d that says no keeps them
  # from it (only for this install, and only if the machine has none of its own).
  local policy=/usr/sbin/policy-rc.d ours=0
  if [ ! -e "$policy" ]; then
    printf '#!/bin/sh\nexit 101\n' > "$policy" && chmod 755 "$policy" && ours=1
  fi
  local rc=0
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
    "${PACKAGES[@]}" || rc=$?
  if [ "$ours" -eq 1 ]; then rm -f "$policy"; fi
  return $rc
}

paths() {
  STATE=$(cd "$1" && pwd)
  CONF=/etc/slurm/slurm.conf
  MUNGE=$STATE/munge
  SOCKET=$MUNGE/munge.socket.2
  NODE=$(hostname -s)
}

env_of() {
  paths "$1"
  echo "export USER=${USER:-$(id -un)}"  # the executor queries squeue -u \$USER
}

# The process of a pid file runs (a zombie waiting for its parent to reap it does not).
running() { kill -0 "$1" 2>/dev/null && [ "$(ps -o stat= -p "$1" | cut -c1)" != Z ]; }
alive() { [ -f "$1" ] && running "$(cat "$1" 2>/dev/null)"; }

start() {
  paths "$1"
  id munge >/dev/null 2>&1 || die "no munge user: install the munge package (cluster.sh install)"
  if [ -e "$CONF" ] && ! grep -q "^$MARK" "$CONF"; then
    die "$CONF exists and is not this test's: a SLURM is set up here; run the test on a machine without one"
  fi
  chmod 0755 "$STATE"  # the munge user enters it (mktemp makes it 0700)
  mkdir -p "$MUNGE" "$STATE/ctld" "$STATE/d" "$STATE/log"
  # munge: a fresh key (read by the munge user only), socket, pid and log in a directory of the munge
  # user that everyone may enter (munged refuses a socket others cannot reach).
  chown munge: "$MUNGE" && chmod 0755 "$MUNGE"
  mungekey --create --keyfile "$MUNGE/munge.key" --force >/dev/null
  chown munge: "$MUNGE/munge.key" && chmod 0400 "$MUNGE/munge.key"
  runuser -u munge -- munged --socket="$SOCKET" --key-file="$MUNGE/munge.key" --pid-file="$MUNGE/munged.pid" \
    --log-file="$MUNGE/munged.log" --seed-file="$MUNGE/munged.seed"
  local cpus mem
  cpus=$(nproc)
  mem=$(awk '/MemTotal/ {printf "%d", $2 / 1024 * 0.8}' /proc/meminfo)  # MB the jobs may ask for
  cat > "$CONF" <<EOF
$MARK of $STATE (tests/slurm/cluster.sh); removed by cluster.sh stop.
ClusterName=rest2rest
SlurmctldHost=$NODE(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$SOCKET
CredType=cred/munge
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/d
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$STATE/log/slurmctld.log
SlurmdLogFile=$STATE/log/slurmd.log
SlurmctldPort=${SLURMCTLD_PORT:-16817}
SlurmdPort=${SLURMD_PORT:-16818}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/filetxt
JobCompLoc=$STATE/log/jobcomp.log
MinJobAge=300
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=main Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF
  slurmctld -f "$CONF"
  slurmd -f "$CONF" -N "$NODE"
  for _ in $(seq 60); do  # the node idle: the cluster takes jobs
    if sinfo -h -N -o '%t' 2>/dev/null | grep -qx idle; then return 0; fi
    sleep 1
  done
  sinfo -N >&2 || true
  tail -n 20 "$STATE/log/slurmctld.log" "$STATE/log/slurmd.log" >&2 || true
  die "the node did not come up within 60 s"
}

stop() {
  paths "$1"
  local pidfile pids=() jobs
  # Jobs still queued or running (an interrupted test): cancel them, so that no job step outlives the cluster.
  if alive "$STATE/slurmctld.pid"; then
    jobs=$(squeue -h -o %i 2>/dev/null || true)
    if [ -n "$jobs" ]; then
      scancel $jobs || true
      for _ in $(seq 60); do [ -z "$(squeue -h -o %i 2>/dev/null)" ] && break; sleep 1; done
    fi
  fi
  for pidfile in "$STATE/slurmd.pid" "$STATE/slurmctld.pid" "$MUNGE/munged.pid"; do
    if alive "$pidfile"; then
      pids+=("$(cat "$pidfile")")
      kill -TERM "$(cat "$pidfile")"
      for _ in $(seq 30); do alive "$pidfile" || break; sleep 0.5; done
      if alive "$pidfile"; then kill -KILL "$(cat "$pidfile")" 2>/dev/null || true; sleep 0.5; fi
    fi
  done
  if [ -e "$CONF" ] && grep -q "^$MARK of $STATE " "$CONF"; then rm -f "$CONF"; fi
  for pid in "${pids[@]}"; do
    if running "$pid"; then die "daemon $pid is still running"; fi
  done
}

case "${1:-}" in
  install) install ;;
  start) [ $# -eq 2 ] || die "usage: cluster.sh start STATE"; start "$2" ;;
  stop) [ $# -eq 2 ] || die "usage: cluster.sh stop STATE"; stop "$2" ;;
  env) [ $# -eq 2 ] || die "usage: cluster.sh env STATE"; env_of "$2" ;;
  *) die "usage: cluster.sh install | start STATE | stop STATE | env STATE" ;;
esac
