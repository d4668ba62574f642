"""Statistics shared by the analyses: per-generation Spearman correlations, moving averages,
bootstrap bands, pairwise Mann-Whitney U tests and t-distribution tail probabilities."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
from scipy import stats


def spearman_to_last(matrix: np.ndarray, rows=None) -> np.ndarray:
    """Spearman correlation of every column of ``matrix`` with its last column.

    Args:
        matrix: float (n, G): e.g. one row per body, one column per generation.
        rows: optional int or bool index of the rows to use.

    Returns:
        float64 (G,); NaN where a column (or the last one) is constant or fewer than 2 rows.
    """
    m = np.asarray(matrix)
    if rows is not None:
        m = m[rows]
    n, g = m.shape
    out = np.full(g, np.nan)
    if n < 2:
        return out
    last = _centred_ranks(m[:, -1])
    if last is None:
        return out
    for k in range(g):  # one column at a time: the 3x3 trajectories do not fit twice in memory
        ranks = _centred_ranks(m[:, k])
        if ranks is not None:
            out[k] = float(ranks @ last / math.sqrt((ranks @ ranks) * (last @ last)))
    return out


def _centred_ranks(column: np.ndarray) -> np.ndarray | None:
    ranks = stats.rankdata(np.asarray(column, np.float64))
    ranks -= ranks.mean()
    return None if not np.any(ranks) else ranks


def top_fraction_rows(values: np.ndarray, fraction: float) -> np.ndarray:
    """int64: indices of the ceil(fraction * n) largest values (ties broken by position)."""
    values = np.asarray(values, np.float64)
    k = max(1, math.ceil(fraction * len(values) - 1e-9))
    order = np.lexsort((np.arange(len(values)), -np.where(np.isnan(values), -np.inf, values)))
    return np.sort(order[:k])


def moving_average(series: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average along the last axis, ignoring NaN.

    Point t is the mean of the non-NaN values at t-window+1 .. t (fewer at the start); NaN if
    all of them are NaN.

    Args:
        series: float (..., T).
        window: >= 1.
    """
    x = np.asarray(series, np.float64)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    valid = ~np.isnan(x)
    sums = np.cumsum(np.where(valid, x, 0.0), axis=-1)
    counts = np.cumsum(valid, axis=-1)
    pad = [(0, 0)] * (x.ndim - 1) + [(1, 0)]
    sums, counts = np.pad(sums, pad), np.pad(counts, pad)
    t = np.arange(x.shape[-1])
    lo = np.maximum(t + 1 - window, 0)
    s = sums[..., t + 1] - sums[..., lo]
    c = counts[..., t + 1] - counts[..., lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(c > 0, s / np.maximum(c, 1), np.nan)


def bootstrap_band(samples: np.ndarray, confidence: float = 0.95, n_resamples: int = 1000,
                   seed: int = 0, max_points: int | None = 500) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over runs with a bootstrap confidence interval, per time point.

    Args:
        samples: float (n_runs, T); NaN entries are left out of their time point.
        confidence: interval level.
        n_resamples: bootstrap resamples (``scipy.stats.bootstrap``, BCa).
        seed: seeds the resampling.
        max_points: compute the interval at most at this many evenly spaced points (the
            smoothed curves it is drawn around change slowly) and interpolate between them;
            None for every point.

    Returns:
        (mean, low, high), float64 (T,) each. The interval is NaN where fewer than 2 runs have
        a value; a point where all runs agree gets a zero-width interval.
    """
    x = np.asarray(samples, np.float64)
    n_t = x.shape[1]
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(x, axis=0) if len(x) else np.full(n_t, np.nan)
    points = np.arange(n_t)
    if max_points is not None and n_t > max_points:
        points = np.unique(np.linspace(0, n_t - 1, max_points).round().astype(np.int64))
    low, high = np.full(len(points), np.nan), np.full(len(points), np.nan)
    rng = np.random.default_rng(seed)
    sub = x[:, points]
    complete = np.all(~np.isnan(sub), axis=0)
    column_sets = [np.flatnonzero(complete)] + [np.array([j]) for j in np.flatnonzero(~complete)]
    for cols in column_sets:
        if not len(cols):
            continue
        data = sub[:, cols]
        if len(cols) == 1:
            data = data[~np.isnan(data[:, 0])]
        if len(data) < 2:
            continue
        low[cols], high[cols] = _bca(data, confidence, n_resamples, rng)
    if len(points) != n_t:
        ok = ~np.isnan(low)
        if ok.sum() >= 1:
            low = np.interp(np.arange(n_t), points[ok], low[ok], left=np.nan, right=np.nan)
            high = np.interp(np.arange(n_t), points[ok], high[ok], left=np.nan, right=np.nan)
        else:
            low, high = np.full(n_t, np.nan), np.full(n_t, np.nan)
    return mean, low, high


def _bca(data: np.ndarray, confidence: float, n_resamples: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """BCa interval of the mean of each column of data (n, k); constant columns get [v, v]."""
    constant = np.all(data == data[:1], axis=0)
    low, high = data[0].astype(np.float64).copy(), data[0].astype(np.float64).copy()
    varying = np.flatnonzero(~constant)
    if len(varying):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = stats.bootstrap((data[:, varying],), np.mean, confidence_level=confidence,
                                  n_resamples=n_resamples, method="BCa", axis=0, vectorized=True,
                                  random_state=rng, batch=max(1, min(n_resamples, 2_000_000 // data.size)))
        lo, hi = res.confidence_interval
        low[varying], high[varying] = lo, hi
    return low, high


def mann_whitney_pairs(groups: dict[str, np.ndarray]) -> list[dict]:
    """Two-sided Mann-Whitney U test of every pair of groups (``scipy.stats.mannwhitneyu``).

    Returns:
        [{"a", "b", "u", "p_value"}] for each pair in the groups' order; p is None when a group
        has no values.
    """
    out = []
    for a, b in itertools.combinations(groups, 2):
        x, y = np.asarray(groups[a], float), np.asarray(groups[b], float)
        if len(x) and len(y):
            res = stats.mannwhitneyu(x, y, alternative="two-sided")
            u, p = float(res.statistic), float(res.pvalue)
        else:
            u, p = None, None
        out.append({"a": a, "b": b, "u": u, "p_value": p})
    return out


def significance_stars(p: float | None) -> str:
    """'***' p < 0.001, '**' p < 0.01, '*' p < 0.05, '' otherwise (the paper's marks)."""
    if p is None or not np.isfinite(p) or p >= 0.05:
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*"


def t_exceed_probability(values, threshold: float) -> dict:
    """Probability that a t distribution fitted to ``values`` is at least ``threshold``.

    Returns:
        {"p": P(X >= threshold) or None, "df", "loc", "scale"}; None entries when there are
        fewer than 3 values or they are all equal (no distribution can be fitted).
    """
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if len(v) < 3 or np.all(v == v[0]):
        return {"p": None, "df": None, "loc": None, "scale": None}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        df, loc, scale = stats.t.fit(v)
    return {"p": float(stats.t.sf(threshold, df, loc, scale)), "df": float(df), "loc": float(loc),
            "scale": float(scale)}
