"""Shared statistics against scipy's reference functions and hand-computed values."""

import numpy as np
import pytest
from scipy import stats

from analysis.stats import (bootstrap_band, mann_whitney_pairs, moving_average, significance_stars,
                            spearman_to_last, t_exceed_probability, top_fraction_rows)


def test_spearman_matches_scipy_per_column():
    rng = np.random.default_rng(0)
    m = np.round(rng.normal(size=(40, 7)), 1)  # ties
    got = spearman_to_last(m)
    want = [stats.spearmanr(m[:, k], m[:, -1]).statistic for k in range(7)]
    assert np.allclose(got, want)
    rows = top_fraction_rows(m[:, -1], 0.25)
    assert len(rows) == 10 and set(rows) == set(np.argsort(-m[:, -1], kind="stable")[:10])
    assert np.allclose(spearman_to_last(m, rows),
                       [stats.spearmanr(m[rows, k], m[rows, -1]).statistic for k in range(7)])


def test_spearman_constant_columns_are_nan():
    m = np.array([[1.0, 5.0, 1.0], [1.0, 4.0, 2.0], [1.0, 3.0, 3.0]])
    got = spearman_to_last(m)
    assert np.isnan(got[0]) and got[1] == pytest.approx(-1) and got[2] == pytest.approx(1)
    assert np.all(np.isnan(spearman_to_last(m[:1])))


def test_top_fraction_rounds_up_and_keeps_one():
    v = np.arange(10.0)
    assert top_fraction_rows(v, 0.01).tolist() == [9]
    assert top_fraction_rows(v, 0.5).tolist() == [5, 6, 7, 8, 9]
    assert len(top_fraction_rows(v, 1.0)) == 10


def test_moving_average_trailing_and_nan():
    x = np.array([[1.0, 2.0, np.nan, 4.0, 5.0]])
    got = moving_average(x, 2)
    assert np.allclose(got[0], [1.0, 1.5, 2.0, 4.0, 4.5])
    assert np.allclose(moving_average(np.arange(5.0), 100), [0, 0.5, 1, 1.5, 2])
    assert np.isnan(moving_average(np.array([np.nan, np.nan, 1.0]), 2)[1])


def test_bootstrap_band_contains_mean_and_handles_degenerate_columns():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(30, 12))
    x[:, 3] = 2.0                 # all runs agree
    x[:28, 5] = np.nan            # two runs only
    x[:29, 6] = np.nan            # one run: no interval
    mean, low, high = bootstrap_band(x, n_resamples=300)
    assert np.allclose(mean, np.nanmean(x, 0))
    ok = ~np.isnan(low)
    assert np.all(low[ok] <= mean[ok] + 1e-12) and np.all(mean[ok] <= high[ok] + 1e-12)
    assert low[3] == high[3] == 2.0 and np.isnan(low[6]) and not np.isnan(low[5])
    ref = stats.bootstrap((x[:, 0],), np.mean, n_resamples=300, method="BCa",
                          random_state=np.random.default_rng(0)).confidence_interval
    assert low[0] == pytest.approx(ref.low, abs=0.15) and high[0] == pytest.approx(ref.high, abs=0.15)


def test_bootstrap_band_interpolates_between_points():
    x = np.tile(np.linspace(0, 1, 50), (5, 1)) + np.random.default_rng(2).normal(0, 0.01, (5, 50))
    mean, low, high = bootstrap_band(x, n_resamples=200, max_points=10)
    assert low.shape == (50,) and np.all(np.isfinite(low)) and np.all(low <= high)


def test_mann_whitney_pairs_and_stars():
    groups = {"a": [1, 2, 3, 4], "b": [5, 6, 7, 8], "c": []}
    tests = mann_whitney_pairs(groups)
    assert [(t["a"], t["b"]) for t in tests] == [("a", "b"), ("a", "c"), ("b", "c")]
    assert tests[0]["p_value"] == pytest.approx(stats.mannwhitneyu([1, 2, 3, 4], [5, 6, 7, 8]).pvalue)
    assert tests[1]["p_value"] is None
    assert [significance_stars(p) for p in (0.2, 0.04, 0.009, 0.0001, None)] == ["", "*", "**", "***", ""]


def test_t_exceed_probability():
    v = [1.0, 1.2, 0.9, 1.1, 1.05, 0.95]
    got = t_exceed_probability(v, 1.3)
    df, loc, scale = stats.t.fit(v)
    assert got["p"] == pytest.approx(stats.t.sf(1.3, df, loc, scale))
    assert t_exceed_probability([1.0, 1.0, 1.0], 2.0)["p"] is None
    assert t_exceed_probability([1.0, 2.0], 2.0)["p"] is None
