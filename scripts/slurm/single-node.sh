#!/usr/bin/env bash
# Opt-in, as root on a Debian machine: sets up a single-node Slurm from Debian's packages
# (slurm-wlm, munge), then runs a sweep for real as a job array (sweep-array.sbatch) plus
# the merge job (merge.sbatch, --dependency=afterok), and checks that the merged
# results.csv is byte for byte the unsharded sweep's. Stops the daemons it started.
#
#   sudo bash scripts/slurm/single-node.sh [SWEEP.toml] [SHARDS]     # default: a 6-run sweep, 3 shards
#
# It writes /etc/slurm/slurm.conf (a copy of an existing one is kept as .swarm-backup) and
# uses /var/spool/slurm*; nothing else of the machine is changed.
set -euo pipefail
cd "$(dirname "$0")/../.."
[[ $(id -u) == 0 ]] || { echo "single-node.sh: run as root (it installs and starts Slurm)" >&2; exit 1; }
shards=${2:-3}
work=$(mktemp -d /tmp/swarm-slurm.XXXXXX)
sweep=${1:-}
if [[ -z "$sweep" ]]; then
    sweep="$work/sweep.toml"
    cat > "$sweep" <<TOML
name = "slurm-example"
scenario = "$PWD/tests/data/short.toml"
seeds = 3
[[parameters]]
path = "radio.uav_to_ugv.loss"
values = [0.0, 0.3]
TOML
fi
sweep=$(realpath "$sweep")

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    echo "single-node.sh: installing slurm-wlm and munge"
    DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends slurm-wlm munge >/dev/null
fi
cargo build --release --quiet
swarm=$PWD/target/release/swarm

# munge: a key and the daemon
[[ -s /etc/munge/munge.key ]] || { mungekey --create --keyfile=/etc/munge/munge.key 2>/dev/null || dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none; }
chown munge:munge /etc/munge/munge.key 2>/dev/null || true
chmod 400 /etc/munge/munge.key
mkdir -p /run/munge && chown munge:munge /run/munge 2>/dev/null || true
started=()
stop() { for d in "${started[@]}"; do pkill -x "$d" || true; done; }
trap stop EXIT
if ! pgrep -x munged >/dev/null; then
    munged --force
    started+=(munged)
fi
for _ in $(seq 1 20); do [[ -S /run/munge/munge.socket.2 ]] && break; sleep 0.5; done
[[ -S /run/munge/munge.socket.2 ]] || { echo "single-node.sh: munged did not start" >&2; exit 1; }

host=$(hostname -s)
cpus=$(nproc)
mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 512 ))
[[ -f /etc/slurm/slurm.conf && ! -f /etc/slurm/slurm.conf.swarm-backup ]] && cp /etc/slurm/slurm.conf /etc/slurm/slurm.conf.swarm-backup
mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm
cat > /etc/slurm/slurm.conf <<CONF
ClusterName=swarm-single
SlurmctldHost=$host
SlurmUser=root
AuthType=auth/munge
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=swarm Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
if ! pgrep -x slurmctld >/dev/null; then slurmctld; started+=(slurmctld); fi
if ! pgrep -x slurmd >/dev/null; then slurmd; started+=(slurmd); fi
for _ in $(seq 1 30); do sinfo -h -o %T 2>/dev/null | grep -qE 'idle|mix|alloc' && break; sleep 1; done
sinfo

echo "single-node.sh: the unsharded sweep, for comparison"
"$swarm" sweep "$sweep" --out "$work/full" --quiet >/dev/null
out="$work/array"
mkdir -p "$out"
cpus_per=$(( cpus >= 2 ? 2 : 1 ))
jid=$(SWARM=$swarm sbatch --parsable --chdir="$work" --cpus-per-task=$cpus_per --mem=1G --array=0-$((shards - 1))%$shards \
    --export=ALL,SWARM="$swarm" scripts/slurm/sweep-array.sbatch "$sweep" "$out")
mid=$(sbatch --parsable --chdir="$work" --mem=1G --dependency=afterok:"$jid" \
    --export=ALL,SWARM="$swarm" scripts/slurm/merge.sbatch "$out")
echo "single-node.sh: array job $jid ($shards shards), merge job $mid"
for _ in $(seq 1 600); do
    [[ -z $(squeue -h -j "$jid,$mid" 2>/dev/null) ]] && break
    sleep 1
done
if cmp -s "$work/full/results.csv" "$out/results.csv"; then
    echo "single-node.sh: OK: the merged results.csv of $shards shards is byte for byte the unsharded one ($work)"
else
    echo "single-node.sh: FAILED: the merged results differ or are missing; see $work/*.out" >&2
    ls -la "$out" >&2 || true
    cat "$work"/*.out >&2 || true
    exit 1
fi
