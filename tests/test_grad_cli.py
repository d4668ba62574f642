"""`python cli.py grad`: printed numbers agree with the written records, figures are drawn
(the library is tested in tests/test_grad.py)."""

import json
import re

import numpy as np
import pandas as pd
from PIL import Image

from test_cli import NUMBER, _cli, _numbers, _one_line_error

WALKER_ID = "1462953"          # [[3, 3, 3], [3, 0, 3], [3, 0, 3]]


def _check_figure(path, min_size=(400, 300)):
    """A real plot: large enough, and not blank (many non-white pixels, several colours)."""
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size[0] >= min_size[0] and im.size[1] >= min_size[1]
        pixels = np.asarray(im.convert("RGB")).reshape(-1, 3)
    drawn = (pixels < 250).any(axis=1)
    assert drawn.mean() > 0.01, drawn.mean()
    assert len(np.unique(pixels[drawn], axis=0)) > 20


def test_grad_train_prints_what_it_logs(tmp_path):
    log = tmp_path / "train.json"
    result = _cli("grad", "train", "--morphology", WALKER_ID, "--iterations", "2", "--horizon", "10",
                  "--out", str(log))
    assert result.returncode == 0, result.stderr
    # the one compile estimate (its figure is this machine's once it has compiled here)
    assert "the first run compiles the differentiable simulator's kernels: " in result.stderr
    assert f"wrote {log}" in result.stdout
    record = json.loads(log.read_text())
    rows = re.findall(rf"^iteration +(\d+) +fitness +({NUMBER}) +\|grad\| ({NUMBER})", result.stdout,
                      re.M)
    assert [int(r[0]) for r in rows] == [0, 1]
    for (_, fitness, norm), logged, logged_norm in zip(rows, record["fitness"], record["grad_norm"]):
        assert float(fitness) == round(logged[0], 4)
        assert float(norm) == float(f"{logged_norm[0]:.2e}")
    (best,) = _numbers(r"best fitness {n}", result.stdout)
    assert best == round(record["best_fitness"][0], 4) == round(max(f[0] for f in record["fitness"]), 4)


def test_grad_compare_prints_and_records_the_same_run_and_draws_it(tmp_path):
    result = _cli("grad", "compare", "--morphology", WALKER_ID, "--generations", "1", "--pop", "2",
                  "--horizon", "10", "--log-every", "1", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "compare.json").read_text())
    row = report["bodies"][0]
    assert row["morphology_id"] == int(WALKER_ID)
    afpo, grad, again, afpo_steps, grad_steps = _numbers(
        rf"id {WALKER_ID}: AFPO {{n}}, gradient {{n}} \(re-evaluated {{n}}; {{n}} / {{n}} env steps\)",
        result.stdout)
    assert (afpo, grad, again) == tuple(round(row[k], 4) for k in ("afpo_best", "grad_best",
                                                                   "grad_best_reevaluated"))
    assert (afpo_steps, grad_steps) == (row["afpo"]["env_steps"][-1], row["grad"]["env_steps"][-1])
    iterations = len(re.findall(r"^gradient iteration", result.stdout, re.M))
    assert iterations >= 1 and report["config"]["grad"]["iterations"] == iterations
    _check_figure(tmp_path / "compare.png")
    summary = _cli("grad", "summary", "--compare", str(tmp_path), "--out", str(tmp_path / "summary.png"))
    assert summary.returncode == 0, summary.stderr
    assert "AFPO (same budget)" in summary.stdout and "gradient, MLP (lr 0.01)" in summary.stdout
    _check_figure(tmp_path / "summary.png")
    table = pd.read_csv(tmp_path / "summary.csv").set_index("method")
    assert table.loc["AFPO (same budget)", "fitness"] == row["afpo_best"]
    assert table.loc["AFPO (same budget)", "env_steps"] == row["afpo"]["env_steps"][-1]


def test_grad_bad_input_is_one_clear_line():
    _one_line_error(_cli("grad", "train", "--morphology", WALKER_ID, "--horizon", "7"), "horizon")


def test_grad_summary_refuses_what_is_not_a_report(tmp_path):
    (tmp_path / "compare.json").write_text("{}")
    _one_line_error(_cli("grad", "summary", "--compare", str(tmp_path)),
                    "is not a `grad compare` report")
