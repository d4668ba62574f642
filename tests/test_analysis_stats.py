"""Shared statistics against scipy's reference functions and hand-computed values."""

import numpy as np
import pytest
from scipy import stats

from analysis.stats import (MIN_CONTROL_RUNS, MIN_RUNS_PER_GROUP, bootstrap_band, exact_mann_whitney,
                            mann_whitney_pairs, moving_average, p_text, predictive_exceed_probability,
                            probability_text, significance_stars, spearman_to_last, top_fraction_rows)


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
    assert tests[0]["method"] == "exact" and tests[0]["constant"] == []
    assert tests[1]["p_value"] is None and tests[1]["reason"] == f"too few runs (n < {MIN_RUNS_PER_GROUP} in a group)"
    assert [significance_stars(p) for p in (0.2, 0.04, 0.009, 0.0001, None)] == ["", "*", "**", "***", ""]


def test_exact_mann_whitney_keeps_ties():
    """scipy's "exact" ignores ties; the exact test here is the permutation distribution of the
    midranks, which scipy's permutation method enumerates the slow way."""
    x, y = [1.0, 1.0, 2.0, 2.0], [2.0, 2.0, 3.0, 3.0, 3.0]  # scipy "exact": 0.063, here 0.095
    want = stats.mannwhitneyu(x, y, method=stats.PermutationMethod(n_resamples=np.inf))
    assert exact_mann_whitney(x, y) == (pytest.approx(want.statistic), pytest.approx(want.pvalue))
    assert exact_mann_whitney(x, y)[1] != pytest.approx(stats.mannwhitneyu(x, y, method="exact").pvalue)
    a, b = [0.3, 1.2, -0.5, 2.2, 0.9, 1.7], [2.5, 3.1, 0.4, 2.8, 1.9, 3.3, 2.0]
    assert exact_mann_whitney(a, b)[1] == pytest.approx(stats.mannwhitneyu(a, b, method="exact").pvalue)


def test_mann_whitney_reports_a_constant_group_and_its_method():
    """Every morph-only run on one body: the group is constant, and the JSON says so."""
    rng = np.random.default_rng(3)
    tests = mann_whitney_pairs({"afpo": rng.normal(-4, 0.5, 20), "morph-only": np.full(100, -1.7)})
    t = tests[0]
    assert t["constant"] == ["morph-only"] and t["n_distinct_b"] == 1 and t["n_distinct_a"] == 20
    assert t["method"] == "exact" and t["u"] == 0.0 and 0 < t["p_value"] < 1e-20
    assert p_text(t["p_value"]) == "p < 1e-6"
    x, y = np.round(rng.normal(size=150), 1), np.round(rng.normal(0.3, 1, 160), 1)  # large, tied
    big = mann_whitney_pairs({"a": x, "b": y})[0]
    assert big["method"] == "asymptotic"
    assert big["p_value"] == pytest.approx(stats.mannwhitneyu(x, y, method="asymptotic").pvalue)
    same = mann_whitney_pairs({"a": [1.0, 1.0, 1.0], "b": [1.0, 1.0, 1.0, 1.0]})[0]
    assert same["p_value"] is None and same["reason"] == "every value is the same"


def test_p_and_probability_text():
    assert [p_text(p) for p in (None, 0.21, 0.0021, 3.4e-5, 2.1e-27)] == [
        "p: n/a", "p = 0.21", "p = 0.0021", "p = 3.4e-05", "p < 1e-6"]
    assert [probability_text(p) for p in (None, 0.99999999999928, 0.94397, 0.0070, 2e-5, 0.99858, 0.7, 0.949)] == [
        "n/a", "> 0.999", "0.944", "0.0070", "< 0.001", "0.9986", "0.70", "0.949"]  # 2 digits of min(p, 1 - p)


def test_predictive_exceed_probability():
    """A t fit to 5 values collapses to a normal (df ~ 1e10); the predictive t keeps df = n - 1
    and widens the scale by sqrt(1 + 1/n)."""
    v = np.array([-1.42, -1.81, -1.73, -2.09, -1.96])
    got = predictive_exceed_probability(v, -3.4)
    m, s, n = v.mean(), v.std(ddof=1), len(v)
    assert got["df"] == 4 and got["scale"] == pytest.approx(s * np.sqrt(1 + 1 / n))
    assert got["p"] == pytest.approx(stats.t.sf((-3.4 - m) / (s * np.sqrt(1.2)), 4))
    assert got["p"] < 1 - 1e-4 < stats.t.sf(-3.4, *stats.t.fit(v))  # the fit's tail is far thinner
    assert got["n_reaching"] == 5 and got["share"] == 1.0
    ci = stats.binomtest(5, 5).proportion_ci(method="exact")
    assert got["share_ci95"] == [pytest.approx(ci.low), pytest.approx(ci.high)]
    few = predictive_exceed_probability(v[:MIN_CONTROL_RUNS - 1], -3.4)
    assert few["p"] is None and few["reason"] == f"too few runs (n < {MIN_CONTROL_RUNS})" and few["share"] == 1.0
    assert predictive_exceed_probability([1.0] * 6, 2.0)["reason"] == "every run has the same value"
    assert predictive_exceed_probability([], 2.0)["share"] is None
