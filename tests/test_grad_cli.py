"""Smoke tests of `python cli.py grad` (the library is tested in tests/test_grad.py)."""

import json

from test_cli import _cli

WALKER_ID = "1462953"          # [[3, 3, 3], [3, 0, 3], [3, 0, 3]]


def test_grad_train_logs_fitness_per_iteration(tmp_path):
    log = tmp_path / "train.json"
    result = _cli("grad", "train", "--morphology", WALKER_ID, "--iterations", "2", "--horizon", "10",
                  "--out", str(log))
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("iteration") == 2 and "best fitness" in result.stdout
    assert len(json.loads(log.read_text())["fitness"]) == 2


def test_grad_compare_writes_plot_and_json(tmp_path):
    result = _cli("grad", "compare", "--morphology", WALKER_ID, "--generations", "1", "--pop", "2",
                  "--horizon", "10", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "compare.json").read_text())
    assert report["bodies"][0]["morphology_id"] == int(WALKER_ID)
    assert (tmp_path / "compare.png").stat().st_size > 0
    summary = _cli("grad", "summary", "--compare", str(tmp_path), "--out", str(tmp_path / "summary.png"))
    assert summary.returncode == 0, summary.stderr
    assert "AFPO (same budget)" in summary.stdout and "gradient, MLP (lr 0.01)" in summary.stdout
    assert (tmp_path / "summary.png").stat().st_size > 0 and (tmp_path / "summary.csv").exists()


def test_grad_bad_input_is_one_clear_line():
    result = _cli("grad", "train", "--morphology", WALKER_ID, "--horizon", "7")
    assert result.returncode == 2
    assert "horizon" in result.stderr and "Traceback" not in result.stderr


def test_grad_summary_refuses_what_is_not_a_report(tmp_path):
    (tmp_path / "compare.json").write_text("{}")
    result = _cli("grad", "summary", "--compare", str(tmp_path))
    assert result.returncode == 2
    assert "is not a `grad compare` report" in result.stderr and "Traceback" not in result.stderr
