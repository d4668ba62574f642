#!/usr/bin/env bash
# The 2x3 study (6,640 bodies) at the paper's landscape budget (population 20, 300 generations:
# 6,299 episodes per body, 4.2e7 episodes in all) and co-optimizers 20 runs x 1,000 generations.
# About 73 h on a 2-core machine (158 episodes/s), so meant for a Ray cluster:
#   RAY_ADDRESS=head:6379 studies/2x3/run.sh
# A 5-hour budget here (population 20, 20 generations) gives a landscape of noise: see
# docs/reproduction.md and studies/2x3/landscape-probe-20gen.
GENERATIONS=${GENERATIONS:-1000} exec "$(dirname "$0")/../study.sh" 2x3 \
    "--generations 300 --pop 20 --batch-size 64 --chunk-size 64 --executor ray ${RAY_ADDRESS:+--address $RAY_ADDRESS}"
