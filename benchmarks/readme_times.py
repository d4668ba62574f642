"""Wall time of every `python cli.py` command of the README at its own budget, run in order in
a fresh folder, as a newcomer would run them (the README quotes these figures).

    python -m benchmarks.readme_times [--folder DIR] [--from N]

``--from N`` starts at the N-th command (1-based) in a folder that holds the earlier ones' files.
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
    args = parser.parse_args(argv)
    folder = args.folder or Path(tempfile.mkdtemp(prefix="readme-times-"))
    folder.mkdir(parents=True, exist_ok=True)
    total = 0.0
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
    print(f"total {total / 60:.1f} min in {folder}")


if __name__ == "__main__":
    main()
