"""Every `python cli.py` command of the README runs as written, in order, in a fresh folder
(budgets shrunk, nothing else changed), and so does its Python example."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.readme_times import TIMES, duration_text, readme_blocks, readme_commands

ROOT = Path(__file__).resolve().parents[1]

# Smaller budgets: (pattern, replacement) applied to each command line; nothing else changes.
BUDGETS = [
    (r"--generations \d+", "--generations 1"), (r"--pop \d+", "--pop 2"),
    (r"--iterations \d+", "--iterations 2"), (r"--sample \d+", "--sample 4"),
    (r"--sizes [\d,]+", "--sizes 1 --precisions f64 --control-steps 2"),
]
EXTRA = {"grad train": ["--horizon", "10"], "grad compare": ["--generations", "1", "--pop", "2",
                                                          "--horizon", "10"],
         "render": ["--steps", "40"]}


def _shrunk(command: str) -> list[str]:
    for pattern, replacement in BUDGETS:
        command = re.sub(pattern, replacement, command)
    args = shlex.split(command)[2:]
    for prefix, extra in EXTRA.items():
        if " ".join(args).startswith(prefix):
            args += extra
    return args


def test_readme_times_are_the_measured_ones():
    """The README's table of times is `benchmarks/readme_times.py --write`'s last measurement,
    with its machine and date."""
    import json

    measured = json.loads(TIMES.read_text())
    readme = (ROOT / "README.md").read_text()
    table = re.findall(r"^\| `(python cli\.py [^`]+)` \| ([^|]+) \|$", readme, re.M)
    assert len(table) >= 8, table
    for command, stated in table:
        assert command in readme_commands(), command          # a command the README runs
        assert stated.strip() == duration_text(measured["seconds"][command]), command
    assert measured["machine"] in readme and measured["date"] in readme


def test_docs_quote_the_measured_times_of_the_readme_commands():
    """Where a doc states the time of a README command, it is the measured one (and says so)."""
    import json

    seconds = json.loads(TIMES.read_text())["seconds"]
    morph_only = next(c for c in seconds if c.startswith("python cli.py coopt morph-only"))
    text = " ".join((ROOT / "docs" / "coopt.md").read_text().split())
    assert (f"took {duration_text(seconds[morph_only])} on a 2-core AMD EPYC with AVX-512 "
            f"(2026-12-24, `docs/readme_times.json`)") in text


def test_readme_lists_the_quick_start():
    commands = readme_commands()
    assert len(commands) >= 10
    assert any("sweep" in c and "--save-controllers" in c and "runs/landscape-2x2" in c
               for c in commands)
    assert all("--out" not in c or "--out runs/" in c for c in commands)


def test_readme_commands_run_in_order_on_a_fresh_folder(tmp_path):
    for command in readme_commands():
        args = _shrunk(command)
        result = subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], cwd=tmp_path,
                                capture_output=True, text=True, timeout=900)
        assert result.returncode == 0, (command, result.stdout[-2000:], result.stderr[-2000:])
        assert "Traceback" not in result.stderr, command
        if "--out" in args:
            written = tmp_path / args[args.index("--out") + 1]
            assert written.exists(), (command, written)
    assert not (tmp_path / "walk.gif").exists() and (tmp_path / "runs" / "walk.gif").exists()


@pytest.mark.parametrize("block", readme_blocks("python"))
def test_readme_python_runs(block, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(block, "README.md", "exec"), {})
