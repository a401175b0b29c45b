#!/usr/bin/env bash
# Merges the shards of sweep-array.sbatch into OUT_DIR/results.csv, summary.md and
# plot.svg, byte for byte what an unsharded sweep writes. Submit it after the array:
#
#   sbatch --dependency=afterok:<array job id> scripts/slurm/merge.sbatch runs/sweeps/stress
#
# It fails (exit 1) naming the runs no shard finished, or (exit 2) when the shards ran
# different grids.
#SBATCH --job-name=swarm-merge
#SBATCH --cpus-per-task=1
#SBATCH --mem=2G
#SBATCH --time=00:30:00
#SBATCH --output=swarm-merge-%j.out
set -euo pipefail
out=${1:?usage: merge.sbatch OUT_DIR}
swarm=${SWARM:-swarm}
shopt -s nullglob
shards=("$out"/shard-*)
(( ${#shards[@]} > 0 )) || { echo "merge.sbatch: no shard-* directories under $out" >&2; exit 1; }
exec "$swarm" sweep merge "${shards[@]}" --out "$out"
