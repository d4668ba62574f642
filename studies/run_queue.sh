#!/usr/bin/env bash
# Every study job this 2-core machine can afford, one after another (each script is resumable):
#   nohup studies/run_queue.sh > /dev/null 2>&1 &
# (studies/2x3/run.sh is for a Ray cluster.) To go on in a later session, possibly on another
# machine: stop the jobs with Ctrl-C (SIGINT) and commit their stored files with their
# checkpoints (checkpoint*.npz, 0.5-2.7 MB a job; evaluator version 2 continues them to the
# same bits on any x86-64 CPU); the landscape removes a batch's checkpoint once it is stored.
cd "$(dirname "$0")/.."
studies/2x2/run.sh && studies/2x2/learning/run.sh && studies/2x2-trainers/run.sh
