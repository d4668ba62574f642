"""Open-loop travelling waves and the gait screen."""

import numpy as np
import pytest

import voxtaichi
from test_cli import _cli
from voxtaichi.gaits import gait_family, screen_gaits, travelling_wave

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
    bad = _cli("screen", "--ids", str(ids), "--sample", "5")
    assert bad.returncode == 2 and "exceeds" in bad.stderr and "Traceback" not in bad.stderr
