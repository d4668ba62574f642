"""Wall time of every `python cli.py` command of the README at its own budget, run in order in
a fresh folder, as a newcomer would run them (the README quotes these figures).

    python -m benchmarks.readme_times [--folder DIR] [--from N]

``--from N`` starts at the N-th command (1-based) in a folder that holds the earlier ones' files.
``--write`` stores the times, with the machine and the date, in ``docs/readme_times.json``, which
the README's table of times quotes (``tests/test_readme.py`` holds the two together).
"""

from __future__ import annotations

import argparse
import re
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMES = ROOT / "docs" / "readme_times.json"


def duration_text(seconds: float) -> str:
    """How the README writes a measured time: "0.8 s", "19 s", "2 min 33 s"."""
    if seconds < 10:
        return f"{seconds:.1f} s"
    if seconds < 60:
        return f"{seconds:.0f} s"
    minutes, rest = divmod(round(seconds), 60)
    return f"{minutes} min {rest} s"


def machine() -> str:
    """The CPU, its cores and whether it has AVX-512 (the project's machines differ by up to 8x)."""
    import os
    import platform

    model = platform.processor() or "unknown CPU"
    try:
        info = Path("/proc/cpuinfo").read_text()
        model = next(line.split(":", 1)[1].strip() for line in info.splitlines() if line.startswith("model name"))
        avx512 = " avx512f" in info
    except (OSError, StopIteration):
        avx512 = False
    return f"{model}, {os.cpu_count()} cores{', AVX-512' if avx512 else ''}"


def readme_blocks(language: str) -> list[str]:
    """The README's fenced code blocks of ``language``."""
    return re.findall(rf"```{language}\n(.*?)```", (ROOT / "README.md").read_text(), re.S)


def readme_commands() -> list[str]:
    """The README's `python cli.py ...` lines, in order, without comments (cluster ones left
    out: they need a running Ray cluster)."""
    lines = [line.split("#")[0].strip() for block in readme_blocks("bash") for line in block.splitlines()]
    return [line for line in lines if line.startswith("python cli.py") and "--address" not in line]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folder", type=Path, default=None, help="working folder (default: a new temporary one)")
    parser.add_argument("--from", dest="first", type=int, default=1, help="first command to run (1-based)")
    parser.add_argument("--write", action="store_true", help=f"store the times in {TIMES.relative_to(ROOT)}")
    args = parser.parse_args(argv)
    folder = args.folder or Path(tempfile.mkdtemp(prefix="readme-times-"))
    folder.mkdir(parents=True, exist_ok=True)
    total, times = 0.0, {}
    for k, command in enumerate(readme_commands(), 1):
        if k < args.first:
            continue
        start = time.perf_counter()
        result = subprocess.run([sys.executable, str(ROOT / "cli.py"), *shlex.split(command)[2:]],
                                cwd=folder, capture_output=True, text=True)
        seconds = time.perf_counter() - start
        total += seconds
        status = "" if result.returncode == 0 else f"  FAILED (exit {result.returncode}): {result.stderr.strip()[-300:]}"
        print(f"{k:2d} {seconds:8.1f} s  {command}{status}", flush=True)
        if result.returncode == 0:
            times[command] = round(seconds, 1)
    print(f"total {total / 60:.1f} min in {folder}")
    if args.write:
        import datetime
        import json

        TIMES.write_text(json.dumps({"machine": machine(), "date": datetime.date.today().isoformat(),
                                     "seconds": times}, indent=1) + "\n")
        print(f"wrote {TIMES}")


if __name__ == "__main__":
    main()
