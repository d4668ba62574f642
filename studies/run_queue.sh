#!/usr/bin/env bash
# The study's long jobs, one after another; each is resumable: rerun this script after any stop.
set -u
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
run() {  # name, then the cli.py arguments
    local name=$1; shift
    mkdir -p "$(dirname "studies/$name")/logs"
    local log="$(dirname "studies/$name")/logs/$(basename "$name").log"
    echo "== $(date -u +%FT%TZ) start $name" >> "$log"
    nice -n 10 "$PY" cli.py "$@" >> "$log" 2>&1
    echo "== $(date -u +%FT%TZ) end $name (exit $?)" >> "$log"
}
run 2x2/landscape sweep --grid 2x2 --generations 300 --pop 20 --seed 0 --batch-size 8 --chunk-size 8 --save-controllers --out studies/2x2/landscape
run 2x2/landscape-pgpe sweep --grid 2x2 --trainer pgpe --generations 300 --pop 20 --seed 0 --batch-size 8 --chunk-size 8 --out studies/2x2/landscape-pgpe
# The previous trainer (version 1), for the before/after comparison: run from its own commit.
if [ ! -d /tmp/voxtaichi-trainer-v1 ]; then git worktree add -f /tmp/voxtaichi-trainer-v1 30ed48e >/dev/null 2>&1; fi
(cd /tmp/voxtaichi-trainer-v1 && PY="$OLDPWD/$PY" && mkdir -p "$OLDPWD/studies/2x2/logs" &&
 nice -n 10 "$PY" cli.py sweep --grid 2x2 --generations 300 --pop 20 --seed 0 --batch-size 8 --chunk-size 8 \
     --out "$OLDPWD/studies/2x2/landscape-v1" >> "$OLDPWD/studies/2x2/logs/landscape-v1.log" 2>&1)
