"""Digests of every record and analysis file of a small end-to-end study: a sweep (with both
trainers), each co-optimizer, both treatments, the updated landscape and `analyze all`. A
refactoring that must leave records bit-identical is checked by running this before and after
and comparing the two JSON files (``--compare``).

    python -m benchmarks.record_digests --out DIR            # writes DIR/digests.json
    python -m benchmarks.record_digests --compare A.json B.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
G = ["--grid", "2x2", "--seed", "3"]
JOBS = [
    ["sweep", *G, "--generations", "4", "--pop", "4", "--batch-size", "16", "--chunk-size", "32",
     "--save-controllers", "--out", "landscape"],
    ["sweep", *G, "--trainer", "pgpe", "--generations", "3", "--pop", "4", "--limit", "8",
     "--out", "landscape-pgpe"],
    *[["coopt", a, *G, "--runs", "3", "--generations", "6", "--checkpoint-every", "4",
       "--out", f"coopt-{a}"] for a in ("afpo", "mip", "map-elites")],
    ["coopt", "morph-only", *G, "--landscape", "landscape", "--runs", "4", "--generations", "30",
     "--out", "coopt-morph-only"],
    ["landscape", "update", "--landscape", "landscape", "--runs", "coopt-afpo", "--runs", "coopt-mip",
     "--runs", "coopt-map-elites", "--out", "landscape-updated"],
    ["coopt", "control-only", *G, "--landscape", "landscape-updated", "--rank", "1", "--runs", "2",
     "--generations", "5", "--out", "control-only"],
    ["analyze", "all", "--landscape", "landscape", *[x for d in ("coopt-afpo", "coopt-mip",
     "coopt-map-elites", "coopt-morph-only", "control-only") for x in ("--runs", d)],
     "--out", "analysis"],
]
VOLATILE = {".lock", ".log"}


def digests(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` (locks and logs left out), by relative path."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.suffix not in VOLATILE}


def compare(a: Path, b: Path) -> int:
    before, after = json.loads(a.read_text()), json.loads(b.read_text())
    differ = [k for k in sorted(set(before) | set(after)) if before.get(k) != after.get(k)]
    for k in differ:
        print(f"differs: {k} ({'missing' if k not in before or k not in after else 'content'})")
    print(f"{len(before) - len([k for k in differ if k in before])} of {len(before)} files identical")
    return 1 if differ else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path)
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    args = parser.parse_args(argv)
    if args.compare:
        return compare(*args.compare)
    if args.out is None:
        parser.error("give --out DIR or --compare A B")
    args.out.mkdir(parents=True, exist_ok=True)
    for job in JOBS:
        start = time.perf_counter()
        result = subprocess.run([sys.executable, str(ROOT / "cli.py"), *job], cwd=args.out,
                                capture_output=True, text=True)
        print(f"{time.perf_counter() - start:7.1f} s  {' '.join(job[:2])}", flush=True)
        if result.returncode:
            print(result.stderr[-2000:])
            return 1
    (args.out / "digests.json").write_text(json.dumps(digests(args.out), indent=1))
    print(f"{len(json.loads((args.out / 'digests.json').read_text()))} files digested into {args.out / 'digests.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
