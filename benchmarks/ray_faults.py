"""A real multi-node Ray cluster on this machine, with nodes killed mid-run: records identical.

A head without CPUs and two worker nodes of one CPU each (separate raylets, each with its own
workers, all on 127.0.0.1: ``benchmarks.loopback_cluster``) run a sweep and a co-optimization
through ``cli.py ... --executor ray --address``. Each is run four ways, and every way must
write the records of the local run:

1. locally (the reference, and the executor's overhead against 2),
2. on the cluster,
3. on the cluster with one worker node SIGKILLed (its raylet and workers) once the run has
   stored its first result; the lost tasks run again on the surviving node, one line each,
4. with the driver SIGKILLed midway, then rerun (it resumes from what it stored).

    python -m benchmarks.ray_faults [--keep DIR]

prints each run's wall time and what was lost and redone; exits 1 if any records differ.
"""

from __future__ import annotations

import argparse
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from benchmarks.loopback_cluster import LoopbackCluster

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ["sweep", "--grid", "2x2", "--generations", "3", "--pop", "4", "--limit", "24",
         "--batch-size", "3", "--chunk-size", "3", "--seed", "1"]
COOPT = ["coopt", "afpo", "--grid", "2x2", "--runs", "4", "--generations", "8",
         "--checkpoint-every", "1", "--seed", "1"]


def _records(directory: Path) -> dict[str, object]:
    """Every record table of a run directory, by file name (manifests and logs left out)."""
    return {p.name: pq.read_table(p) for p in sorted(directory.glob("*.parquet"))}


def _same(a: Path, b: Path) -> bool:
    """Whether two run directories hold the same rows (file boundaries may differ)."""
    def rows(d):
        tables = _records(d)
        pools = [t for n, t in tables.items() if n.startswith(("pool-", "part-"))]
        joined = pa.concat_tables(pools).combine_chunks()
        others = {n: t for n, t in tables.items() if not n.startswith(("pool-", "part-"))}
        return joined, others
    (pa_, oa), (pb, ob) = rows(a), rows(b)
    return pa_.equals(pb) and oa.keys() == ob.keys() and all(oa[k].equals(ob[k]) for k in oa)


def _cli(args, out: Path, *, address: str | None = None, env=None, kill=None) -> tuple[float, str]:
    """Runs cli.py; ``kill(proc)`` is polled while it runs. Returns (seconds, stderr)."""
    cmd = [sys.executable, str(ROOT / "cli.py"), *args, "--out", str(out)]
    if address:
        cmd += ["--executor", "ray", "--address", address]
    start = time.perf_counter()
    log = out.parent / f"{out.name}.log"
    with open(log, "w") as err:
        proc = subprocess.Popen(cmd, cwd=ROOT, stderr=err, stdout=subprocess.DEVNULL, env=env)
        while proc.poll() is None:
            if kill is not None and kill(proc):
                kill = None
            time.sleep(0.2)
    seconds = time.perf_counter() - start
    text = log.read_text()
    if proc.returncode not in (0, -signal.SIGKILL):
        raise RuntimeError(f"{' '.join(args[:2])} failed ({proc.returncode}):\n{text[-3000:]}")
    return seconds, text


def _stored(out: Path) -> int:
    return len(list(out.glob("part-*.parquet"))) + len(list(out.glob("pool-*.parquet")))


def run(keep: Path | None = None, outcomes: list | None = None) -> int:
    """Runs every check (printing as it goes); returns 1 if any records differ. ``outcomes``
    receives (job, how, records identical, note) per run."""
    root = Path(keep or tempfile.mkdtemp(prefix="ray-faults-"))
    root.mkdir(parents=True, exist_ok=True)
    outcomes = [] if outcomes is None else outcomes
    failures = 0
    for name, args in (("sweep", SWEEP), ("coopt", COOPT)):
        print(f"== {name}: {' '.join(args)}", flush=True)
        local = root / f"{name}-local"
        seconds, _ = _cli(args, local)
        print(f"  local executor: {seconds:7.1f} s", flush=True)
        cluster = LoopbackCluster()
        try:
            cluster.start(workers=2)
            runs = {}
            seconds, _ = _cli(args, root / f"{name}-ray", address=cluster.address, env=cluster.env)
            runs["ray, 2 worker nodes"] = (root / f"{name}-ray", seconds, "")

            killed = []
            def kill_node(proc, out=root / f"{name}-node-killed"):
                if _stored(out) >= 1:
                    killed.append(cluster.kill_worker_node())
                    return True
                return False
            seconds, text = _cli(args, root / f"{name}-node-killed", address=cluster.address,
                                 env=cluster.env, kill=kill_node)
            lost = [line for line in text.splitlines() if "was lost with its node" in line]
            runs["ray, a worker node SIGKILLed"] = (root / f"{name}-node-killed", seconds,
                                                     f"raylet {killed} killed; {len(lost)} task(s) redone")
            cluster.add_worker()  # two nodes again for the driver kill

            def kill_driver(proc, out=root / f"{name}-driver-killed"):
                if _stored(out) >= 2:
                    proc.send_signal(signal.SIGKILL)
                    return True
                return False
            first, _ = _cli(args, root / f"{name}-driver-killed", address=cluster.address,
                            env=cluster.env, kill=kill_driver)
            kept = _stored(root / f"{name}-driver-killed")
            again, text = _cli(args, root / f"{name}-driver-killed", address=cluster.address,
                               env=cluster.env)
            runs["ray, driver SIGKILLed and rerun"] = (root / f"{name}-driver-killed", first + again,
                                                        f"{kept} file(s) kept at the kill")
        finally:
            cluster.stop()
        for label, (out, seconds, note) in runs.items():
            same = _same(local, out)
            failures += not same
            outcomes.append((name, label, same, note))
            print(f"  {label:<34} {seconds:7.1f} s  records {'identical' if same else 'DIFFER'}"
                  f"{'; ' + note if note else ''}", flush=True)
            if note.endswith("0 task(s) redone"):
                print("  (the node died between tasks: nothing was in flight on it)")
    if keep is None:
        shutil.rmtree(root, ignore_errors=True)
    return 1 if failures else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="keep the runs in this directory")
    return run(parser.parse_args(argv).keep)


if __name__ == "__main__":
    sys.exit(main())
