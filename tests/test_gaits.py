"""Open-loop travelling waves and the gait screen."""

import numpy as np
import pytest

import voxtaichi
from test_cli import _cli
from voxtaichi.gaits import gait_family, perturbed_gaits, screen_gaits, travelling_wave
from voxtaichi.perturbation import perturbed

BODIES = np.array([[[3, 3, 3], [3, 0, 3], [3, 0, 3]],
                   [[0, 4, 4], [3, 3, 0], [1, 0, 0]],
                   [[4, 4, 4], [4, 1, 4], [2, 0, 2]]])


def test_waves_lag_a_quarter_cycle_per_column_or_row():
    along_cols = travelling_wave((2, 3), 8, period=4)                    # one control step per quarter
    assert np.allclose(along_cols[:, 0], along_cols[:, 3])              # same column, other row
    assert np.allclose(along_cols[1:, 1], along_cols[:-1, 0])           # one column right: one step later
    along_rows = travelling_wave((2, 3), 8, period=4, axis="row")
    assert np.allclose(along_rows[:, 0], along_rows[:, 2])              # same row, other column
    assert np.allclose(along_rows[1:, 3], along_rows[:-1, 0])
    leading = travelling_wave((2, 3), 8, period=4, direction=-1)
    assert np.allclose(leading[:-1, 1], leading[1:, 0])                 # one column right: one step earlier
    assert along_cols.min() >= 0.6 and along_cols.max() <= 1.6
    np.testing.assert_allclose(along_cols[4:], along_cols[:-4], atol=1e-12)   # period 4 control steps
    with pytest.raises(ValueError, match="axis"):
        travelling_wave((3, 3), 4, axis="diagonal")
    with pytest.raises(ValueError, match="period"):
        travelling_wave((3, 3), 5, period=0)


def test_screen_takes_each_bodys_best_gait_independent_of_batch_size():
    family = gait_family()
    assert len(family) == 12 and len({tuple(g.items()) for g in family}) == 12
    whole = screen_gaits(BODIES, periods=(4, 8))
    assert whole["all"].shape == (3, 8)
    wave = travelling_wave((3, 3), 100, **gait_family((4, 8))[2])
    direct = voxtaichi.rollout_open_loop(BODIES, np.broadcast_to(wave, (3,) + wave.shape))["fitness"]
    np.testing.assert_array_equal(whole["all"][:, 2], direct)
    np.testing.assert_array_equal(whole["fitness"], whole["all"].max(axis=1))
    assert whole["all"][np.arange(3), whole["gait"]].tolist() == whole["fitness"].tolist()
    one_by_one = screen_gaits(BODIES, periods=(4, 8), batch_size=1)
    np.testing.assert_array_equal(one_by_one["all"], whole["all"])


def test_perturbed_gaits_rerun_each_bodys_gait_independent_of_batch_size():
    screened = screen_gaits(BODIES, periods=(4, 8))
    exact = perturbed_gaits(BODIES, screened["gait"], n=2, scale=0.0, periods=(4, 8))
    np.testing.assert_array_equal(exact, np.repeat(screened["fitness"][:, None], 2, axis=1))
    moved = perturbed_gaits(BODIES, screened["gait"], n=3, periods=(4, 8))
    assert moved.shape == (3, 3) and np.all(np.isfinite(moved))
    assert not np.array_equal(moved, np.repeat(screened["fitness"][:, None], 3, axis=1))
    np.testing.assert_array_equal(perturbed_gaits(BODIES, screened["gait"], n=3, periods=(4, 8),
                                                  batch_size=1), moved)
    np.testing.assert_array_equal(perturbed_gaits(BODIES[1:], screened["gait"][1:], n=3,
                                                  periods=(4, 8)), moved[1:])   # not the batch's


def test_perturbations_are_relative_and_keyed_by_the_values():
    values = np.array([[1.0, 0.0], [-2.0, 3.0]])
    draws = perturbed(values, n=4, scale=1e-3)
    assert draws.shape == (4, 2, 2) and np.all(draws[:, 0, 1] == 0.0)       # zeros stay zero
    assert 0 < np.abs(draws[:, values != 0] / values[values != 0] - 1).max() < 1e-2   # relative
    np.testing.assert_array_equal(perturbed(values, n=4, scale=1e-3), draws)
    assert not np.array_equal(perturbed(values, n=4, scale=1e-3, seed=1), draws)
    assert not np.array_equal(perturbed(values + 1, n=4, scale=1e-3) - 1, draws)


def test_screen_cli_ranks_and_writes_csv(tmp_path):
    ids = tmp_path / "ids.txt"
    ids.write_text("1462953\n93\n")
    result = _cli("screen", "--ids", str(ids), "--sample", "0", "--out", str(tmp_path / "s.csv"))
    assert result.returncode == 0, result.stderr
    import pandas as pd
    table = pd.read_csv(tmp_path / "s.csv")
    assert sorted(table.morphology_id) == [93, 1462953]
    assert table.fitness.is_monotonic_decreasing and list(table["rank"]) == [1, 2]
    assert list(table.task) == ["Walker-v0"] * 2             # what `analyze compare` reads it as
    assert "robust_fitness" not in table
    result = _cli("screen", "--ids", str(ids), "--sample", "0", "--perturbations", "3",
                  "--out", str(tmp_path / "r.csv"))
    assert result.returncode == 0, result.stderr
    robust = pd.read_csv(tmp_path / "r.csv")
    assert robust.fitness.tolist() == table.fitness.tolist()
    assert (robust.perturbed_low <= robust.robust_fitness).all() and (robust.robust_fitness <= robust.perturbed_high).all()
    bad = _cli("screen", "--ids", str(ids), "--sample", "5")
    assert bad.returncode == 2 and "exceeds" in bad.stderr and "Traceback" not in bad.stderr
