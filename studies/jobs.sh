# Sourced by the study scripts: `job STUDY NAME cli.py-arguments...` runs one resumable job at
# nice NICE (default 10), appending its output to STUDY/logs/NAME.log with start and end
# stamps; a failing job stops the script.
PY=${PY:-.venv/bin/python}
NICE=${NICE:-10}
job() {
    local study=$1 name=$2; shift 2
    mkdir -p "$study/logs"
    local log="$study/logs/$name.log" status=0
    echo "== $(date -u +%FT%TZ) start $name: cli.py $*" >> "$log"
    nice -n "$NICE" "$PY" cli.py "$@" >> "$log" 2>&1 || status=$?
    echo "== $(date -u +%FT%TZ) end $name (exit $status)" >> "$log"
    return $status
}

# Waits for every background job of the calling script; fails if any failed.
wait_all() {
    local status=0 pid
    for pid in $(jobs -p); do wait "$pid" || status=$?; done
    return $status
}
