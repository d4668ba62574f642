#!/usr/bin/env bash
# The generality study's comparisons across its tasks (README.md): each task's gait screen under
# round-off perturbations, then, for every complete study (its `analyze all` has run, and its
# landscape of medians exists), the trainer against the gaits (trainer-vs-gaits/) and the
# findings table (findings.md, figures in docs/generality/). Seconds, after the screens
# (35 to 80 s a task on a 2-core machine, each written once).
set -eu
cd "$(dirname "$0")/../.."
source studies/jobs.sh
T=studies/2x2-tasks O=studies/2x2-tasks/trainer-vs-gaits
STUDIES="Walker-v0=studies/2x2 ObstacleTraverser-v1=studies/2x2-ObstacleTraverser-v1
         BidirectionalWalker-v0=studies/2x2-BidirectionalWalker-v0"
FINDINGS=""
for study in $STUDIES; do
    task=${study%%=*} S=${study#*=} G=$T/robust-gaits/${study%%=*}.csv
    [ -f $G ] || job $T robust-gaits screen --grid 2x2 --task $task --sample 0 --perturbations 16 --top 0 --out $G
    if [ -f $S/analysis/report.json ] && [ -d $S/landscape-robust ]; then
        job $T trainer-vs-gaits analyze compare --a $G --b $S/landscape \
            --labels "best of 12 open-loop gaits,paper's trainer (as swept)" --name swept-$task --out $O
        job $T trainer-vs-gaits analyze compare --a $G --b $S/landscape-updated --updated \
            --labels "best of 12 open-loop gaits,T (the best any run found)" --name T-$task --out $O
        job $T trainer-vs-gaits analyze compare --a $G --b $S/landscape-updated --updated --robust \
            --labels "best gait's median under perturbations,T (the best any run found)" --name robust-T-$task --out $O
        job $T trainer-vs-gaits analyze compare --a $G --b $S/landscape-robust --robust \
            --labels "best gait's median under perturbations,trainer's median under perturbations" \
            --name robust-both-$task --out $O
        FINDINGS="$FINDINGS --study $task=$S/analysis"
    fi
done
nice -n "$NICE" "$PY" cli.py analyze findings $FINDINGS --figures docs/generality > $T/findings.md
echo "wrote $O and $T/findings.md"
