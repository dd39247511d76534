#!/usr/bin/env bash
# A single-node Slurm on this Debian machine, for `make test-cluster` (README, "Cluster").
#
# As root: installs the distribution's slurm-wlm and munge, writes /etc/slurm/slurm.conf for this
# host (its hostname, nproc CPUs, 95% of `free -m` memory, one partition `local`), starts munged,
# slurmctld and slurmd directly (no systemd) and waits until the node takes jobs. Idempotent:
# a second run rewrites the same config and restarts only daemons that are not running (or all
# of them when the config changed). Accounting: none (sacct asks slurmctld, which keeps finished
# jobs MinJobAge = 1 h), plus one line per finished job in /var/log/slurm/jobcomp.log.
# Processes are tracked by /proc (proctrack/linuxproc) and tasks are not bound (task/none): no
# cgroups needed, so it runs in a container.
set -euo pipefail

if [ "$(id -u)" != 0 ]; then
    echo "envs/slurm-local.sh: run as root (it installs packages and starts daemons)" >&2
    exit 1
fi

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null \
    || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
    apt-get update -q
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
        slurm-wlm munge
fi

host=$(hostname -s)
cpus=$(nproc)
memory_mb=$(free -m | awk '/^Mem:/ {print int($2 * 0.95)}')
conf=/etc/slurm/slurm.conf
log_dir=/var/log/slurm
mkdir -p /etc/slurm "$log_dir" /var/lib/slurm/slurmctld /var/lib/slurm/slurmd /run/munge

new_conf=$(mktemp)
cat >"$new_conf" <<EOF
# Written by envs/slurm-local.sh: single-node Slurm on $host.
ClusterName=local
SlurmctldHost=$host
SlurmUser=root
AuthType=auth/munge
StateSaveLocation=/var/lib/slurm/slurmctld
SlurmdSpoolDir=/var/lib/slurm/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=$log_dir/slurmctld.log
SlurmdLogFile=$log_dir/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$log_dir/jobcomp.log
MinJobAge=3600
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
NodeName=$host CPUs=$cpus RealMemory=$memory_mb State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
changed=0
if ! cmp -s "$new_conf" "$conf"; then
    install -m 644 "$new_conf" "$conf"
    changed=1
fi
rm -f "$new_conf"

running() { pgrep -x "$1" >/dev/null; }

# Stops the daemon of a pid file and waits until it has exited (it removes the file earlier).
stop() {
    local pid
    pid=$(cat "$1" 2>/dev/null || true)
    if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then
        kill "$pid"
        for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.2; done
    fi
}

if ! running munged; then
    [ -s /etc/munge/munge.key ] || mungekey --create --force
    chown munge:munge /etc/munge/munge.key /run/munge
    chmod 400 /etc/munge/munge.key
    runuser -u munge -- /usr/sbin/munged
fi
munge -n | unmunge >/dev/null || { echo "munge does not work; see /var/log/munge/" >&2; exit 1; }

if [ "$changed" = 1 ]; then
    stop /run/slurmd.pid
    stop /run/slurmctld.pid
fi
running slurmctld || /usr/sbin/slurmctld
running slurmd || /usr/sbin/slurmd

# The node registers within seconds; bring it back if an earlier run left it down or drained.
for _ in $(seq 60); do
    state=$(sinfo -h -n "$host" -o %T 2>/dev/null || true)
    case "$state" in
        idle* | mixed* | allocated* | completing*) break ;;
        down* | drain* | fail*) scontrol update NodeName="$host" State=RESUME || true ;;
    esac
    sleep 1
done
state=$(sinfo -h -n "$host" -o %T 2>/dev/null || true)
case "$state" in
    idle* | mixed* | allocated* | completing*) ;;
    *)
        echo "envs/slurm-local.sh: node $host is '${state:-unknown}' after 60 s;" \
            "see $log_dir/slurmctld.log and $log_dir/slurmd.log" >&2
        exit 1
        ;;
esac
echo "Slurm up: node $host ($cpus CPUs, $memory_mb MB), partition local (default)"
