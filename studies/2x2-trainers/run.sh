#!/usr/bin/env bash
# The 2x2 trainer comparisons (docs/landscape.md, README.md here): the paper's trainer on every
# 2x2 body (landscape/, as the 2x2 study's), the same space and episode budget trained by PGPE
# and by the project's previous trainer (version 1, run from its own commit in a temporary
# worktree), and the paper's trainer with another seed on the top bodies. Resumable: rerun after
# any stop. STUDY_DIR: another folder (e.g. a fresh one, to recompute everything).
set -eu
cd "$(dirname "$0")/../.."
source studies/jobs.sh
S=${STUDY_DIR:-studies/2x2-trainers}
job $S landscape sweep --grid 2x2 --seed 0 --generations 300 --pop 20 --batch-size 8 \
    --chunk-size 8 --save-controllers --out $S/landscape &
job $S landscape-pgpe sweep --grid 2x2 --seed 0 --trainer pgpe --generations 300 --pop 20 \
    --batch-size 8 --chunk-size 8 --out $S/landscape-pgpe &
OLD=/tmp/voxtaichi-trainer-v1
[ -d $OLD ] || git worktree add -f $OLD 30ed48e >/dev/null
ROOT=$PWD
(cd $OLD && PY=$ROOT/.venv/bin/python && source $ROOT/studies/jobs.sh &&
 job $ROOT/$S landscape-v1 sweep --grid 2x2 --seed 0 --generations 300 --pop 20 --batch-size 8 \
     --chunk-size 8 --out $ROOT/$S/landscape-v1) &
wait_all  # side by side: one sweep process keeps about one core busy
# The comparisons (figures and JSON in $S/trainers/).
job $S compare-pgpe analyze compare --a $S/landscape --b $S/landscape-pgpe \
    --labels "paper AFPO,PGPE" --name pgpe-vs-afpo --out $S/trainers
job $S compare-v1 analyze compare --a $S/landscape-v1 --b $S/landscape \
    --labels "trainer v1,paper AFPO (v2)" --name afpo-v2-vs-v1 --out $S/trainers
# The noise floor: the paper's AFPO again with another seed on the 20 bodies in the top 10% of
# either landscape (top-either-ids.txt), against seed 0 on those bodies.
job $S landscape-seed1-top sweep --grid 2x2 --seed 1 --generations 300 --pop 20 --batch-size 20 \
    --chunk-size 20 --ids $S/top-either-ids.txt --out $S/landscape-seed1-top
job $S compare-seed1 analyze compare --a $S/landscape --b $S/landscape-seed1-top --common \
    --labels "paper AFPO seed 0,paper AFPO seed 1" --name afpo-seed1-vs-seed0-top --out $S/trainers
