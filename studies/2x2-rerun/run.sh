#!/usr/bin/env bash
# The 2x2 study re-run with evaluator version 2 (closed-loop values the same on every CPU) at the
# committed budgets of studies/2x2/run.sh; when complete it replaces studies/2x2. Resumable:
# rerun after any stop, and finished jobs return at once.
set -eu
cd "$(dirname "$0")/../.."
export STUDY_DIR=studies/2x2-rerun
# morph-only and the analysis record the paths of their inputs, so they run after this folder
# has replaced studies/2x2 (README.md here); these steps do not
export STEPS=${STEPS:-landscape coopt control-only}
source studies/jobs.sh
# studies/2x2/run.sh's jobs: its landscape in batches of 8 bodies, each stored when it finishes;
# at a session's end the jobs are stopped with Ctrl-C and committed with their checkpoints
exec studies/2x2/run.sh
