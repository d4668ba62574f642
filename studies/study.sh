#!/usr/bin/env bash
# One reproduction study, every job in order:  studies/study.sh GRID "SWEEP OPTIONS"
# (studies/2x2/run.sh and studies/2x3/run.sh call it with their budgets). Each job is resumable:
# rerun after any stop and finished jobs return at once; logs go to studies/GRID/logs/, one
# file per job. Co-optimizer budgets: RUNS (default 20) x GENERATIONS (default 500);
# control-only: CONTROL_RUNS (default 5) runs of the same length on each of T's 5 best bodies.
# A larger GENERATIONS than stored runs the stored runs on (coopt --extend), and what depends
# on them (T, its 5 best bodies, the analysis) is redone.
# STEPS picks steps (default all: "landscape coopt morph-only control-only analysis"); the
# co-optimizers need no landscape, so STEPS=coopt runs them before the landscape exists.
# TASK runs the study on another task than Walker-v0 (studies/2x2-<task>/run.sh).
set -eu
GRID=$1 SWEEP=$2
cd "$(dirname "$0")/.."
source studies/jobs.sh
S=${STUDY_DIR:-studies/$GRID}   # STUDY_DIR: elsewhere, e.g. a smoke run at tiny budgets
G="--grid $GRID --seed 0${TASK:+ --task $TASK}"
BUDGET="--generations ${GENERATIONS:-500} --checkpoint-every 50 --extend"
STEPS=" ${STEPS:-landscape coopt morph-only control-only analysis} "
step() { [[ $STEPS == *" $1 "* ]]; }

# 1. The landscape: every viable body's controller trained by the paper's trainer.
if step landscape; then
    job $S landscape sweep $G $SWEEP --out $S/landscape
fi
# 1b. The landscape of medians: each stored controller re-run under round-off perturbations (17
#     episodes a body), and its analyses beside the sweep's (studies/2x2-tasks/README.md).
if step landscape; then
    job $S landscape-robust landscape robust --dir $S/landscape --out $S/landscape-robust
    job $S landscape-robust-analysis analyze compare --a $S/landscape --b $S/landscape-robust \
        --labels "as swept,median under perturbations" --name robust-vs-swept --out $S/landscape-robust-analysis
    for a in distribution ruggedness; do
        job $S landscape-robust-analysis analyze $a --landscape $S/landscape-robust --out $S/landscape-robust-analysis
    done
fi
# 2. The three co-optimizers at the paper's settings (population 20, one random individual per
#    generation), fewer runs and generations.
#    The three run side by side: a generation's controllers and task run in serial Python
#    around the simulator, so side by side they keep the cores busier than one after another.
if step coopt; then
    for algorithm in afpo mip map-elites; do
        job $S coopt-$algorithm coopt $algorithm $G --runs ${RUNS:-20} $BUDGET --out $S/coopt-$algorithm &
    done
    wait_all
fi
# 3. Morphology-only evolution at the paper's settings (100 runs, population 10, 1,000 generations).
if step morph-only; then
    job $S coopt-morph-only coopt morph-only --landscape $S/landscape $G --out $S/coopt-morph-only
fi
# 4. The updated landscape T (rebuilt each time: seconds, and the same values when the runs are
#    unchanged; the Parquet files' bytes also name the pyarrow that wrote them), and control-only
#    runs on its five best bodies.
if step control-only || step analysis; then
    RUNS_DIRS="--runs $S/coopt-afpo --runs $S/coopt-mip --runs $S/coopt-map-elites"
    rm -rf $S/landscape-updated
    job $S landscape-updated landscape update --landscape $S/landscape $RUNS_DIRS --out $S/landscape-updated
    BODIES=$($PY cli.py landscape best --dir $S/landscape-updated --n 5 --ids-only)
fi
if step control-only; then
    for body in $BODIES; do
        job $S control-only-$body coopt control-only --morphology $body $G --runs ${CONTROL_RUNS:-5} \
            $BUDGET --out $S/control-only-$body &
    done
    wait_all
fi
# 5. Every analysis and the report, the records in this order (analysis/report.json names them;
#    tests/test_studies.py reruns it from there).
if step analysis; then
    ALL=$(for d in $S/coopt-* $(for b in $BODIES; do echo $S/control-only-$b; done); do echo "--runs $d"; done)
    job $S analysis analyze all --landscape $S/landscape $ALL --out $S/analysis
fi
