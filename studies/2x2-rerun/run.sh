#!/usr/bin/env bash
# The 2x2 study re-run with evaluator version 2 (closed-loop values the same on every CPU) at the
# committed budgets of studies/2x2/run.sh; when complete it replaces studies/2x2. Resumable:
# rerun after any stop, and finished jobs return at once.
set -eu
cd "$(dirname "$0")/../.."
export STUDY_DIR=studies/2x2-rerun
source studies/jobs.sh
# The landscape in batches of 56 bodies (1,120 robots per simulator batch instead of 160); the
# batch size never changes results, and a running batch checkpoints every 5 minutes of work.
job $STUDY_DIR landscape sweep --grid 2x2 --seed 0 --generations 300 --pop 20 --batch-size 56 \
    --chunk-size 8 --save-controllers --out $STUDY_DIR/landscape
exec studies/2x2/run.sh
