#!/usr/bin/env bash
# The paper's 2x2 experiment on ObstacleTraverser-v1 (the generality study: studies/2x2-tasks/README.md):
# the landscape at the paper's budget (population 20, 300 generations: 6,299 episodes per
# body), co-optimizers 20 runs x 1,000 generations, morphology-only, control-only on T's five
# best bodies, the landscape update and `analyze all`. Every job is resumable: rerun after
# any stop (NICE=19 keeps it out of the way of other work).
TASK=ObstacleTraverser-v1 STUDY_DIR=studies/2x2-ObstacleTraverser-v1 GENERATIONS=${GENERATIONS:-1000} exec "$(dirname "$0")/../study.sh" 2x2 \
    "--generations 300 --pop 20 --batch-size 8 --chunk-size 8 --save-controllers"
