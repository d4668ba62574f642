#!/usr/bin/env bash
# The merge step: joins OUT/shard-* into OUT/landscape, checking that they are the complete,
# distinct shards of one sweep (`cli.py landscape merge`).
#   sbatch --dependency=afterok:ARRAY_JOB studies/slurm/merge.sbatch OUT
#SBATCH --job-name=voxtaichi-merge
#SBATCH --cpus-per-task=1
set -euo pipefail
OUT=$1
cd "${SLURM_SUBMIT_DIR:-.}"
exec "${PY:-.venv/bin/python}" cli.py landscape merge "$OUT"/shard-* --out "$OUT/landscape"
