#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for trying `--executor slurm` and for CI.
#   tools/slurm-single-node.sh up DIR     install (Debian: slurm-wlm, munge) if missing, write DIR/slurm.conf,
#                                         start munged, slurmctld and slurmd; prints `export SLURM_CONF=...`
#   tools/slurm-single-node.sh down DIR   stop the daemons this script started in DIR
# Needs root (as CI and the dev machines run). No accounting database: without slurmdbd, `sacct` says
# "accounting storage is disabled", and gaitlab reads job states from `scontrol show job` instead.
set -euo pipefail
cmd=${1:?usage: slurm-single-node.sh up|down DIR}
D=$(realpath -m "${2:?usage: slurm-single-node.sh up|down DIR}")

if [ "$cmd" = down ]; then
  for f in slurmd slurmctld; do
    [ -f "$D/$f.pid" ] && kill "$(cat "$D/$f.pid")" 2>/dev/null || true
  done
  [ -f "$D/munged.started" ] && pkill -x munged 2>/dev/null || true
  exit 0
fi
[ "$cmd" = up ] || { echo "unknown command $cmd (up|down)" >&2; exit 2; }

if ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
  echo "installing slurm-wlm and munge from the Debian packages" >&2
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
fi
mkdir -p "$D"/{spool,state,log}
cat > "$D/slurm.conf" <<CONF
ClusterName=gaitlab
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
SlurmctldPort=16817
SlurmdPort=16818
AuthType=auth/munge
StateSaveLocation=$D/state
SlurmdSpoolDir=$D/spool
SlurmctldPidFile=$D/slurmctld.pid
SlurmdPidFile=$D/slurmd.pid
SlurmctldLogFile=$D/log/slurmctld.log
SlurmdLogFile=$D/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
SchedulerType=sched/builtin
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
MinJobAge=3600
NodeName=localhost CPUs=$(nproc) RealMemory=$(( $(free -m | awk '/Mem:/{print $2}') - 1024 )) State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
mkdir -p /run/munge /var/log/munge /var/lib/munge /etc/munge
[ -f /etc/munge/munge.key ] || { dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null; chmod 400 /etc/munge/munge.key; }
if ! pgrep -x munged >/dev/null; then munged --force; touch "$D/munged.started"; fi
export SLURM_CONF="$D/slurm.conf"
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 60); do
  sinfo -h -o %T 2>/dev/null | grep -qE 'idle|mixed|allocated' && break
  sleep 1
done
sinfo -h -o '%P %D %T %c' >&2
echo "export SLURM_CONF=$SLURM_CONF"
