#!/usr/bin/env bash
# A one-node Slurm cluster on the loopback for tests/cli_slurm.rs: munged with its own key,
# slurmctld and slurmd as root, every file (config, key, state, logs, sockets) under one
# folder, ports of their own so that a real Slurm on the machine is not touched.
#
#   tests/slurm/cluster.sh start DIR   start it; prints `export SLURM_CONF=DIR/slurm.conf`
#   tests/slurm/cluster.sh stop DIR    stop the daemons it started (by their pid files)
#
# Needs root and Debian's slurm-wlm and munge (scripts/test.sh installs them). No systemd.
set -euo pipefail

cmd=${1:-}; dir=${2:-}
if [[ -z "$cmd" || -z "$dir" ]]; then
    echo "usage: $0 start|stop DIR" >&2; exit 2
fi

fail() { echo "cluster.sh: $*" >&2; exit 1; }

stop() {
    for p in slurmd slurmctld munged; do
        if [[ -f "$dir/$p.pid" ]]; then
            pid=$(cat "$dir/$p.pid")
            kill "$pid" 2>/dev/null || true
            for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
            kill -9 "$pid" 2>/dev/null || true
            rm -f "$dir/$p.pid"
        fi
    done
}

if [[ "$cmd" == stop ]]; then stop; exit 0; fi
[[ "$cmd" == start ]] || fail "unknown command $cmd (start or stop)"

[[ $(id -u) -eq 0 ]] || fail "must run as root: slurmd starts jobs as their user and munged \
needs its key owned by the user it runs as (run the tests as root, or with sudo)"
for b in munged slurmctld slurmd sbatch squeue scancel scontrol; do
    command -v "$b" >/dev/null || fail "$b is missing: apt-get install -y slurm-wlm munge \
(scripts/test.sh installs them when it runs as root)"
done

mkdir -p "$dir"/{munge,state,spool,logs}
dir=$(cd "$dir" && pwd)
stop
chmod 700 "$dir/munge"
# A key of our own (munged wants it 0400 and owned by the user it runs as).
if [[ ! -s "$dir/munge/munge.key" ]]; then
    dd if=/dev/urandom of="$dir/munge/munge.key" bs=1024 count=1 status=none
fi
chmod 400 "$dir/munge/munge.key"
munged --force --key-file="$dir/munge/munge.key" --socket="$dir/munge/munge.socket" \
    --pid-file="$dir/munged.pid" --log-file="$dir/logs/munged.log" --seed-file="$dir/munge/seed" \
    || fail "munged did not start (see $dir/logs/munged.log)"

# Ports derived from nothing shared with a real cluster (6817/6818 are Slurm's defaults).
ctl_port=${SEG3D_SLURM_PORT:-16817}
d_port=$((ctl_port + 1))
cpus=$(nproc)
mem=$(awk '/MemTotal/ { print int($2 / 1024 * 0.8) }' /proc/meminfo)
cat > "$dir/slurm.conf" <<CONF
ClusterName=seg3dtest
SlurmctldHost=localhost
SlurmctldPort=$ctl_port
SlurmdPort=$d_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$dir/munge/munge.socket
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/logs/slurmctld.log
SlurmdLogFile=$dir/logs/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$dir/logs/jobcomp.txt
MpiDefault=none
ReturnToService=2
MinJobAge=3600
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=test Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$dir/slurm.conf"
slurmctld -f "$SLURM_CONF" || fail "slurmctld did not start (see $dir/logs/slurmctld.log)"
slurmd -f "$SLURM_CONF" || fail "slurmd did not start (see $dir/logs/slurmd.log)"
# Up when the node is idle.
for _ in $(seq 150); do
    state=$(sinfo -h -N -o '%t' 2>/dev/null | head -1 || true)
    if [[ "$state" == idle* ]]; then
        echo "export SLURM_CONF=$SLURM_CONF"; exit 0
    fi
    sleep 0.2
done
fail "the node did not come up in 30 s (state '${state:-none}'; see $dir/logs/slurmctld.log and slurmd.log)"
