#!/usr/bin/env bash
# The pilot that picks K, the inner generations of `coopt --learning es:K`, for the 2x2 learning
# study: AFPO on 2x2, 4 runs, every arm at the episodes of 200 plain generations per run
# (20 + 199 x 21 = 4,199), Lamarckian ES with 10 samples per inner generation, K in 1 and 3
# (K = 10 costs 109 episodes a learner: the initial population alone would take 2,200 of the
# 4,199, leaving about two generations).
# Resumable: rerun after any stop. Judged with `analyze learning` (README.md).
set -eu
cd "$(dirname "$0")/../.."
source studies/jobs.sh
S=studies/learning-pilot
G="--grid 2x2 --seed 0 --runs 4 --checkpoint-every 10"
BUDGET=4199
job $S plain coopt afpo $G --generations 200 --out $S/afpo
for K in 1 3; do
    job $S es-$K coopt afpo $G --generations 2000 --budget-episodes $BUDGET \
        --learning es:$K --learning-pop 10 --out $S/afpo-es-$K
done
# The gradient variant at the same cost: grad:3 (3 Adam steps through the differentiable
# simulator) costs 5 episodes a learner, against es:3's 33. Its records hold only on the torch
# kernels that wrote them, so a resume on another kind of CPU is refused (docs/learning.md).
# Its training runs in one process on about one core, so the 4 runs go as 2 jobs of 2 side by
# side (--run-ids gives the same runs as one invocation).
for ids in 0,1 2,3; do
    job $S grad-3-runs-${ids/,/-} coopt afpo ${G/--runs 4 /} --generations 2000 --budget-episodes $BUDGET \
        --learning grad:3 --run-ids $ids --out $S/afpo-grad-3-runs-${ids/,/-} &
done
wait_all
