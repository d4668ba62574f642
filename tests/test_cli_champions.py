"""Watching co-optimization results: `render --coopt DIR --run R`, `draw --coopt`, and
`render --morphology ID --weights W` for any body."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evo.coopt.records import lineage_bodies, read_champion
from fake_coopt import write_fake_study

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("views")
    land, dirs = write_fake_study(root, generations=8, runs=2, control_bodies=1)
    return root, {d.name: d for d in dirs}


def cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "cli.py", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


def test_read_champion_and_its_lineage(study):
    _, dirs = study
    afpo = next(d for n, d in dirs.items() if "afpo" in n)
    grid, body, weights, fitness = read_champion(afpo, 1)
    assert grid == "2x2" and weights.shape == (804,) and np.isfinite(fitness)
    shape, trail = lineage_bodies(afpo, 1)
    assert shape == (2, 2) and trail[-1][0] == body
    assert all(a[1] < b[1] and a[0] != b[0] for a, b in zip(trail, trail[1:]))
    with pytest.raises(ValueError, match="no run 7"):
        read_champion(afpo, 7)
    morph = next(d for n, d in dirs.items() if "morph" in n)
    with pytest.raises(ValueError, match="hold no controllers"):
        read_champion(morph, 0)


def test_render_and_draw_a_run_champion(study, tmp_path):
    root, dirs = study
    afpo = next(d for n, d in dirs.items() if "afpo" in n)
    done = cli("render", "--coopt", afpo, "--run", 0, "--steps", 10, "--out", tmp_path / "champ.gif")
    assert done.returncode == 0, done.stderr
    assert "run 0's champion: morphology" in done.stderr and (tmp_path / "champ.gif").stat().st_size > 0
    done = cli("draw", "--coopt", afpo, "--run", 0, "--out", tmp_path / "line.png")
    assert done.returncode == 0, done.stderr
    grid, body, weights, _ = read_champion(afpo, 0)
    np.save(tmp_path / "w.npy", weights)
    done = cli("render", "--morphology", body, "--grid", grid, "--weights", tmp_path / "w.npy",
               "--steps", 10, "--out", tmp_path / "same.gif")
    assert done.returncode == 0, done.stderr
    done = cli("render", "--coopt", afpo, "--landscape", afpo, "--out", tmp_path / "x.gif")
    assert done.returncode == 2 and "one controller source" in done.stderr
