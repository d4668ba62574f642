#!/usr/bin/env bash
# The 2x2 lifetime-learning study (docs/learning.md): AFPO and MIP, each with Lamarckian and
# Baldwinian ES (`--learning es:3 --learning-pop 10`, K = 3 from studies/learning-pilot; learners:
# body mutants and random newcomers), 20 runs per arm at the episodes per run of the study's
# plain runs (20 + 999 x 21 = 20,999: --budget-episodes), seed 0 as they. The no-learning arms
# are the study's own coopt-afpo and coopt-mip.
# In 4 pieces of 5 runs (PIECES, default "0 1 2 3"); a piece's 4 arms run side by side, each
# into its own directory (`analyze learning` joins the directories of one arm). Resumable: rerun
# after any stop; finished pieces return at once. Last, once the study's landscape and plain
# runs are complete, `analyze learning` on all arms (analysis/). LEARNING_DIR, BASE, BUDGET and
# RUNS_PER_PIECE override the folders and budgets (a smoke run elsewhere at a tiny budget).
# Its jobs run at nice 19 (NICE), so that beside other work (the tests) they take only idle time.
set -eu
HERE=$(cd "$(dirname "$0")" && pwd)
cd "$HERE/../../.."
S=${LEARNING_DIR:-${HERE#$PWD/}}   # this folder, from the repository root
BASE=${BASE:-$(dirname "$S")}      # the study: its landscape and its plain co-optimizer runs
NICE=${NICE:-19}          # behind anything else on the machine
source studies/jobs.sh
BUDGET=${BUDGET:-20999}
RUNS_PER_PIECE=${RUNS_PER_PIECE:-5}
LEARNING="--learning es:3 --learning-pop 10"
G="--grid 2x2 --seed 0 --generations 1000 --checkpoint-every 10 --budget-episodes $BUDGET"
arms="afpo-lamarckian afpo-baldwinian mip-lamarckian mip-baldwinian"
PIECES=${PIECES:-0 1 2 3}
n=$(wc -w <<< "$PIECES")
echo "cost: $n piece(s) x 4 arms x $RUNS_PER_PIECE runs x at most $BUDGET episodes" \
     "= at most $(( n * 4 * RUNS_PER_PIECE * BUDGET )) episodes"
for piece in $PIECES; do
    first=$(( piece * RUNS_PER_PIECE )) last=$(( (piece + 1) * RUNS_PER_PIECE - 1 ))
    ids=$(seq -s, $first $last)
    for arm in $arms; do
        algorithm=${arm%-*} inheritance=${arm#*-}
        job $S $arm-$piece coopt $algorithm $G $LEARNING --inheritance $inheritance \
            --run-ids $ids --out $S/$arm-runs-$first-$last &
    done
    wait_all
done

if "$PY" cli.py status --require-complete $BASE/landscape $BASE/coopt-afpo $BASE/coopt-mip > /dev/null 2>&1; then
    RUNS=$(for d in $BASE/coopt-afpo $BASE/coopt-mip $S/*-runs-*; do echo "--runs $d"; done)
    job $S analysis analyze learning --landscape $BASE/landscape $RUNS --out $S/analysis
else
    echo "analysis: waits for $BASE's landscape, coopt-afpo and coopt-mip to be complete"
fi
