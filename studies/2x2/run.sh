#!/usr/bin/env bash
# The 2x2 reproduction study, every job in order. Each job is resumable: rerun this script after
# any stop and finished jobs return at once ("nothing to do"). Run from anywhere:
#   nohup studies/2x2/run.sh &          (logs in studies/2x2/logs/, one file per job)
set -eu
cd "$(dirname "$0")/../.."
source studies/jobs.sh
S=studies/2x2
G="--grid 2x2 --seed 0"

# 1. Landscape at the paper's budget: population 20, 300 generations (6,299 episodes per body).
job $S landscape sweep $G --generations 300 --pop 20 --batch-size 8 --chunk-size 8 \
    --save-controllers --out $S/landscape
# 2. The three co-optimizers: the paper's settings (population 20, one random individual per
#    generation) on 10 runs x 500 generations each.
for algorithm in afpo mip map-elites; do
    job $S coopt-$algorithm coopt $algorithm $G --runs 10 --generations 500 --checkpoint-every 50 \
        --out $S/coopt-$algorithm
done
# 3. Morphology-only evolution at the paper's settings (100 runs, population 10, 1,000 generations).
job $S coopt-morph-only coopt morph-only --landscape $S/landscape $G --out $S/coopt-morph-only
# 4. The updated landscape T, and control-only runs on its five best bodies.
RUNS="--runs $S/coopt-afpo --runs $S/coopt-mip --runs $S/coopt-map-elites"
[ -d $S/landscape-updated ] || job $S landscape-updated landscape update --landscape $S/landscape $RUNS \
    --out $S/landscape-updated
CONTROL=""
for body in $($PY cli.py landscape best --dir $S/landscape-updated --n 5 --ids-only); do
    job $S control-only-$body coopt control-only --morphology $body $G --runs 5 --generations 500 \
        --checkpoint-every 50 --out $S/control-only-$body
    CONTROL="$CONTROL --runs $S/control-only-$body"
done
# 5. Every analysis and the report.
job $S analysis analyze all --landscape $S/landscape $RUNS --runs $S/coopt-morph-only $CONTROL \
    --out $S/analysis
