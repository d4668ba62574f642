#!/usr/bin/env bash
# A one-node SLURM cluster on this machine (slurmctld + slurmd on localhost, munge for
# authentication), for trying the array scripts and for tests/test_slurm.py. Needs root and
# Debian's slurm-wlm (apt-get install slurm-wlm).
#   studies/slurm/local-cluster.sh start DIR    # writes DIR/slurm.conf, starts the daemons
#   export SLURM_CONF=DIR/slurm.conf            # then sbatch, squeue, sinfo use it
#   studies/slurm/local-cluster.sh stop DIR
set -euo pipefail
action=$1 dir=$(realpath -m "$2")
host=$(hostname -s)
case $action in
start)
    mkdir -p "$dir/state" "$dir/spool" "$dir/log"
    cpus=$(nproc)
    cat > "$dir/slurm.conf" <<CONF
ClusterName=voxtaichi-local
SlurmctldHost=$host(127.0.0.1)
AuthType=auth/munge
SlurmUser=root
SlurmctldPort=${SLURMCTLD_PORT:-6817}
SlurmdPort=${SLURMD_PORT:-6818}
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
    if ! pgrep -x munged >/dev/null; then
        mkdir -p /run/munge && chown munge:munge /run/munge
        su -s /bin/sh munge -c munged 2>/dev/null || munged --force
    fi
    slurmctld -f "$dir/slurm.conf"
    slurmd -f "$dir/slurm.conf"
    for _ in $(seq 60); do   # until the node takes jobs
        if SLURM_CONF=$dir/slurm.conf sinfo -h -o %t 2>/dev/null | grep -qE '^(idle|mix|alloc)'; then
            echo "SLURM up: export SLURM_CONF=$dir/slurm.conf"; exit 0
        fi
        sleep 1
    done
    echo "SLURM did not come up; see $dir/log" >&2; exit 1 ;;
stop)
    for pid in "$dir/slurmd.pid" "$dir/slurmctld.pid"; do
        [[ -f $pid ]] && kill "$(cat "$pid")" 2>/dev/null || true
    done ;;
*) echo "usage: $0 start|stop DIR" >&2; exit 2 ;;
esac
