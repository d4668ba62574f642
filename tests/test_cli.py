"""Smoke tests of the command line (the library is tested directly elsewhere)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=600)


def test_space_count():
    result = _cli("space", "count", "--grid", "2x3")
    assert result.returncode == 0, result.stderr
    assert "6,640 viable 2x3 morphologies" in result.stdout


def test_simulate_prints_fitness_and_distance():
    result = _cli("simulate", "--body", "3,3,3/3,0,3/3,0,3", "--steps", "50")
    assert result.returncode == 0, result.stderr
    assert "fitness" in result.stdout and "distance" in result.stdout and "50 env steps" in result.stdout


def test_bad_body_is_one_clear_line():
    result = _cli("simulate", "--body", "3,3,1/0,0,0/1,1,1")
    assert result.returncode == 2
    assert "not 4-connected" in result.stderr and "Traceback" not in result.stderr
