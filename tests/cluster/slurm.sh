#!/usr/bin/env bash
# A one-node SLURM cluster on this host, for the workflow's cluster test.
#
#   tests/cluster/slurm.sh start   # install (Debian packages, as root), configure, start, wait idle
#   tests/cluster/slurm.sh stop    # stop the daemons
#   tests/cluster/slurm.sh status  # sinfo
#
# The node has this host's real CPU count and memory. Finished jobs stay visible to `squeue`
# and `scontrol` for a day (MinJobAge), which is what the Snakemake executor is configured to
# read (workflow/profiles/slurm-cpu), and every finished job is also written with its state by
# the controller's job-completion log (jobcomp/filetxt, $SLURM_STATE/jobcomp.log), which the
# test reads as the controller's own record. No accounting database is needed.
set -euo pipefail
SLURM_STATE=${SLURM_STATE:-/var/lib/faultdem-slurm}
CONF_DIR=/etc/slurm
HOST=$(hostname -s)

need_root() {
  if [ "$(id -u)" != 0 ]; then
    echo "slurm.sh: must run as root (it installs packages and starts daemons)" >&2
    exit 2
  fi
}

install_packages() {
  if command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v munged >/dev/null; then
    return
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y -q slurm-wlm munge >/dev/null 2>&1 || {
    apt-get update -q >/dev/null
    apt-get install -y -q slurm-wlm munge >/dev/null
  }
}

write_config() {
  local cpus mem_mb
  cpus=$(nproc)
  # leave 10 % of the memory to the host
  mem_mb=$(awk '/MemTotal/ {printf "%d", $2 / 1024 * 0.9}' /proc/meminfo)
  mkdir -p "$CONF_DIR" "$SLURM_STATE"/{ctld,d} /var/log/slurm /run/munge /var/lib/munge /var/log/munge /etc/munge
  cat >"$CONF_DIR/slurm.conf" <<CONF
ClusterName=faultdem-test
SlurmctldHost=$HOST
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$SLURM_STATE/ctld
SlurmdSpoolDir=$SLURM_STATE/d
SlurmctldPidFile=$SLURM_STATE/slurmctld.pid
SlurmdPidFile=$SLURM_STATE/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/filetxt
JobCompLoc=$SLURM_STATE/jobcomp.log
MinJobAge=86400
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
NodeName=$HOST CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=main Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF
  if [ ! -s /etc/munge/munge.key ]; then
    dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null
  fi
  chown -R munge:munge /etc/munge /var/lib/munge /var/log/munge /run/munge 2>/dev/null || true
  chmod 0700 /etc/munge
  chmod 0400 /etc/munge/munge.key
}

start() {
  need_root
  install_packages
  write_config
  # a fresh cluster every time: no daemons, jobs or completion records of an earlier start
  stop_slurm
  : >"$SLURM_STATE/jobcomp.log"
  pgrep -x munged >/dev/null || runuser -u munge -- munged --force 2>/dev/null || munged --force
  slurmctld -c
  slurmd -c
  for _ in $(seq 1 60); do
    state=$(sinfo -h -N -n "$HOST" -o %T 2>/dev/null || true)
    if [ "$state" = idle ]; then
      echo "slurm.sh: node $HOST idle ($(nproc) CPUs)"
      return 0
    fi
    if [ "$state" = unknown ] || [ "$state" = down ] || [ "$state" = "down*" ]; then
      scontrol update nodename="$HOST" state=resume 2>/dev/null || true
    fi
    sleep 1
  done
  echo "slurm.sh: node $HOST not idle after 60 s (state: ${state:-none}); see /var/log/slurm/" >&2
  exit 1
}

stop_slurm() {
  for daemon in slurmd slurmctld; do
    pkill -x "$daemon" 2>/dev/null || true
  done
  for _ in $(seq 1 20); do
    pgrep -x slurmd >/dev/null || pgrep -x slurmctld >/dev/null || return 0
    sleep 0.5
  done
}

stop() {
  stop_slurm
  pkill -x munged 2>/dev/null || true
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  status) sinfo ;;
  *) echo "usage: $0 start|stop|status" >&2; exit 2 ;;
esac
