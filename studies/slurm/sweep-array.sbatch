#!/usr/bin/env bash
# One shard of a landscape sweep per array task:
#   sbatch --array=0-$((N-1)) studies/slurm/sweep-array.sbatch OUT "SWEEP OPTIONS"
# Task I trains block I of N of the selection (`cli.py sweep --shard I/N`) into OUT/shard-I.
# Each task is resumable: a requeued or resubmitted task continues from what it stored.
# studies/slurm/submit.sh submits the array and the merge step after it.
#SBATCH --job-name=voxtaichi-sweep
#SBATCH --cpus-per-task=1
#SBATCH --requeue
set -euo pipefail
OUT=$1 OPTIONS=$2
N=${SHARDS:-$((SLURM_ARRAY_TASK_MAX + 1))}
I=$SLURM_ARRAY_TASK_ID
cd "${SLURM_SUBMIT_DIR:-.}"
export VOXTAICHI_THREADS=${SLURM_CPUS_PER_TASK:-1}
# shellcheck disable=SC2086  # OPTIONS is a list of options
exec "${PY:-.venv/bin/python}" cli.py sweep $OPTIONS --shard "$I/$N" --out "$OUT/shard-$I"
