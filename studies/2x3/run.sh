#!/usr/bin/env bash
# The 2x3 study (6,640 bodies): the landscape at about four hours of a 2-core machine
# (population 10, 20 generations: 219 episodes per body; batches over a local Ray instance, one
# worker per core), co-optimizers 20 runs x 1,000 generations (GENERATIONS=500 first gives the
# same runs' first half; rerunning with 1,000 extends them).
GENERATIONS=${GENERATIONS:-1000} exec "$(dirname "$0")/../study.sh" 2x3 \
    "--generations 20 --pop 10 --batch-size 64 --chunk-size 64 --executor ray"
