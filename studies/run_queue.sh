#!/usr/bin/env bash
# Every study job this 2-core machine can afford, one after another (each script is resumable):
#   nohup studies/run_queue.sh > /dev/null 2>&1 &
# (studies/2x3/run.sh is for a Ray cluster.) A co-optimization's checkpoint is not committed:
# let each one finish on the machine that started it (a rerun elsewhere recomputes it from
# generation 0, checking the stored chunks).
cd "$(dirname "$0")/.."
studies/2x2/run.sh && studies/2x2/trainers.sh
