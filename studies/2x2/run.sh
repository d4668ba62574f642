#!/usr/bin/env bash
# The 2x2 study (112 bodies): the landscape at the paper's budget (population 20, 300
# generations: 6,299 episodes per body), co-optimizers 20 runs x 1,000 generations.
GENERATIONS=${GENERATIONS:-1000} exec "$(dirname "$0")/../study.sh" 2x2 \
    "--generations 300 --pop 20 --batch-size 8 --chunk-size 8 --save-controllers"
