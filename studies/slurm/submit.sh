#!/usr/bin/env bash
# A sweep as a SLURM array of N shards, then the merge step once all have succeeded:
#   studies/slurm/submit.sh N OUT "SWEEP OPTIONS" [sbatch options...]
# e.g. studies/slurm/submit.sh 64 /scratch/landscape-3x3 "--grid 3x3 --save-controllers" --partition=cpu
# Prints the two job ids (array, merge). Run from the repository root.
set -euo pipefail
N=$1 OUT=$2 OPTIONS=$3; shift 3
here=$(dirname "$0")
mkdir -p "$OUT/logs"
array=$(sbatch --parsable --array=0-$((N - 1)) --output="$OUT/logs/shard-%a.out" \
        --export=ALL,SHARDS=$N "$@" "$here/sweep-array.sbatch" "$OUT" "$OPTIONS")
merge=$(sbatch --parsable --dependency=afterok:${array%%;*} --output="$OUT/logs/merge.out" \
        "$@" "$here/merge.sbatch" "$OUT")
echo "$array $merge"
