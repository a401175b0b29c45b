#!/usr/bin/env bash
# A swarm sweep as a Slurm job array: each array task runs one shard of the grid
# (`swarm sweep FILE --shard env` reads SLURM_ARRAY_TASK_ID / _MIN / _COUNT) into its own
# directory on the shared file system. Submit it together with the merge job:
#
#   jid=$(sbatch --parsable --array=0-15%8 scripts/slurm/sweep-array.sbatch configs/sweeps/stress.toml runs/sweeps/stress)
#   sbatch --dependency=afterok:$jid scripts/slurm/merge.sbatch runs/sweeps/stress
#
# (--array=0-N%P: N+1 shards, at most P at a time.) A task that fails or is preempted can be
# resubmitted as it is (`sbatch --array=<its id> …`): its finished runs are not run again.
#SBATCH --job-name=swarm-sweep
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=02:00:00
#SBATCH --output=swarm-sweep-%A_%a.out
set -euo pipefail
sweep=${1:?usage: sweep-array.sbatch SWEEP.toml OUT_DIR}
out=${2:?usage: sweep-array.sbatch SWEEP.toml OUT_DIR}
swarm=${SWARM:-swarm}
: "${SLURM_ARRAY_TASK_ID:?submit this script as a job array (sbatch --array=0-N)}"
shard_dir="$out/shard-$SLURM_ARRAY_TASK_ID"
mkdir -p "$shard_dir"
# /dev/shm is where a run's vehicles and world meet: every run needs some of it
exec "$swarm" sweep "$sweep" --shard env --out "$shard_dir" --jobs "${SLURM_CPUS_PER_TASK:-1}" --quiet
