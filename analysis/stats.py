"""Statistics shared by the analyses: per-generation Spearman correlations, moving averages,
bootstrap bands, pairwise Mann-Whitney U tests, Student-t predictive tail probabilities, and the
minimum amounts of data below which an analysis says so instead of stating a result."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
from scipy import stats

# ------------------------------------------------------------------ minimum data for a statement
# Below these an analysis reports "too few ..." (naming the minimum) instead of a statistic.
MIN_RUNS_PER_GROUP = 3     # Mann-Whitney: 1 or 2 run champions are no distribution; even 3 vs 3
#                            cannot reach an exact two-sided p below 0.1 (2 / C(6, 3))
MIN_SPEARMAN_BODIES = 10   # a Spearman curve: 2 bodies give only +-1; below 10 one swap of two
#                            neighbouring ranks moves rho by >= 12 / (n (n^2 - 1)) (0.1 at n = 5),
#                            the whole margin of the "stays above 0.9" flat region
MIN_GROUP_BODIES = 10      # a group's quartiles rest on at least 2 or 3 bodies on each side
MIN_FUNCTIONAL_BODIES = 2 * MIN_GROUP_BODIES  # "actuators do not decide fitness" compares at
#                            least two groups of functional bodies
WALKS_FROM = -4.4          # the paper: fitness below -4.4 is a body that does not locomote
#                            (Walker-v0's idle fitness, -0.05 on each of 100 control steps, plus
#                            0.6 of reward; `walks_from` gives it for any task)
MOVES_BY = 0.6             # the reward above the idle fitness that counts as doing something
MIN_WALKING_BODIES = MIN_FUNCTIONAL_BODIES  # T ranks bodies only where enough of them walk: the
#                            rest stand at about -5, their order a matter of round-off, so a
#                            finding that reads T (selection against it, its champions, its
#                            top bodies) states nothing on a T with fewer walkers (t_support)
MIN_CONTROL_RUNS = 5       # a tail probability from a sample sd: at n = 5 the sd's 95% interval
#                            spans a factor 4.8, at n = 4 already 6.6 and at n = 3 12 (the paper ran 10)
EXACT_MAX_COST = 5e7       # exact Mann-Whitney while n_small^2 * n_total^2 stays below this
#                            (milliseconds); beyond it both groups are large and the normal
#                            approximation is accurate
P_FLOOR = 1e-6             # printed p-values: below this "p < 1e-6"; smaller values say nothing
#                            more, and the normal approximation's tail is not that precise
PROBABILITY_FLOOR = 1e-3   # printed tail probabilities from 5-10 runs: "< 0.001" / "> 0.999";
#                            beyond them the number is the normal model's tail, not the data's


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
    """Two-sided Mann-Whitney U test of every pair of groups (non-finite values left out).

    Run champions tie often (a constant group: every morph-only run on one body), so the test
    is tie-aware either way, and the method is written down: ``exact`` enumerates every split
    of the pooled values into the two group sizes, ties kept as midranks (the permutation
    distribution, exact with or without ties; scipy's own "exact" assumes no ties) while that
    is cheap (``EXACT_MAX_COST``); otherwise scipy's ``asymptotic`` normal approximation with
    tie and continuity correction, accurate when both groups are large but not deep in its tail
    (print with ``p_text``).

    Returns:
        [{"a", "b", "n_a", "n_b", "u" (of a), "p_value", "method", "n_distinct_a",
        "n_distinct_b", "constant" (the groups whose values are all equal), "reason"}] for each
        pair in the groups' order; u and p are None, with the reason, when a group has fewer
        than ``MIN_RUNS_PER_GROUP`` values or all values are equal.
    """
    out = []
    for a, b in itertools.combinations(groups, 2):
        x, y = _finite(groups[a]), _finite(groups[b])
        row = {"a": a, "b": b, "n_a": len(x), "n_b": len(y), "u": None, "p_value": None, "method": None,
               "n_distinct_a": len(np.unique(x)), "n_distinct_b": len(np.unique(y)),
               "constant": [k for k, v in ((a, x), (b, y)) if len(v) > 1 and np.all(v == v[0])], "reason": None}
        if min(len(x), len(y)) < MIN_RUNS_PER_GROUP:
            row["reason"] = f"too few runs (n < {MIN_RUNS_PER_GROUP} in a group)"
        elif np.all(np.r_[x, y] == x[0]):
            row["reason"] = "every value is the same"
        else:
            row.update(zip(("u", "p_value", "method"), _mann_whitney(x, y)))
        out.append(row)
    return out


def _finite(values) -> np.ndarray:
    v = np.asarray(values, np.float64).reshape(-1)
    return v[np.isfinite(v)]


def _mann_whitney(x: np.ndarray, y: np.ndarray) -> tuple[float, float, str]:
    n_small, n_total = min(len(x), len(y)), len(x) + len(y)
    if n_small ** 2 * n_total ** 2 <= EXACT_MAX_COST:
        u, p = exact_mann_whitney(x, y)
        return u, p, "exact"
    res = stats.mannwhitneyu(x, y, alternative="two-sided", method="asymptotic")
    return float(res.statistic), float(res.pvalue), "asymptotic"


def exact_mann_whitney(x, y) -> tuple[float, float]:
    """U of x and the exact two-sided permutation p, 2 min(P(U <= u), P(U >= u)) capped at 1,
    over all C(n, len(x)) equally likely splits of the pooled values (midranks for ties).

    The splits are counted by rank sum, not listed: a count per (subset size, doubled rank
    sum), one pooled value at a time.
    """
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    ranks2 = np.rint(2 * stats.rankdata(np.r_[x, y])).astype(np.int64)  # midranks doubled: integers
    k = min(len(x), len(y))
    top = int(np.sort(ranks2)[-k:].sum())
    counts = np.zeros((k + 1, top + 1))
    counts[0, 0] = 1.0
    for r in ranks2:
        counts[1:, r:] = counts[1:, r:] + counts[:-1, :top + 1 - r]
    dist = counts[k]
    dist /= dist.sum()
    small = ranks2[:len(x)] if len(x) == k else ranks2[len(x):]
    observed = int(small.sum())
    p = min(1.0, 2 * min(dist[:observed + 1].sum(), dist[observed:].sum()))
    u = (ranks2[:len(x)].sum() / 2) - len(x) * (len(x) + 1) / 2
    return float(u), float(p)


def p_text(p: float | None) -> str:
    """A p-value as printed: 'p = 0.21', 'p = 3.4e-05', 'p < 1e-6' (below ``P_FLOOR``), 'p: n/a'."""
    if p is None or not np.isfinite(p):
        return "p: n/a"
    if p < P_FLOOR:
        return f"p < {P_FLOOR:.0e}".replace("e-0", "e-")
    return f"p = {p:.2g}" if p >= 1e-3 else f"p = {p:.1e}"


def probability_text(p: float | None) -> str:
    """A tail probability from a few runs: 2 significant digits of p or, above 0.5, of 1 - p
    (0.0070, 0.94, 0.9986), '< 0.001' / '> 0.999' beyond ``PROBABILITY_FLOOR`` (the model's
    tail, not the data), 'n/a'."""
    if p is None or not np.isfinite(p):
        return "n/a"
    if p < PROBABILITY_FLOOR:
        return f"< {PROBABILITY_FLOOR:g}"
    if p > 1 - PROBABILITY_FLOOR:
        return f"> {1 - PROBABILITY_FLOOR:g}"
    if p <= 0.5:
        return f"{p:#.2g}"
    decimals = 1 - math.floor(math.log10(float(f"{1 - p:.2g}")))
    return f"{p:.{decimals}f}"


def significance_stars(p: float | None) -> str:
    """'***' p < 0.001, '**' p < 0.01, '*' p < 0.05, '' otherwise (the paper's marks)."""
    if p is None or not np.isfinite(p) or p >= 0.05:
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*"


PREDICTIVE = "Student-t predictive: sample mean and sd, df = n - 1, scale sd * sqrt(1 + 1/n)"


def predictive_exceed_probability(values, threshold: float) -> dict:
    """P(one more run reaches ``threshold``) from a few runs' values, and the share that did.

    A maximum-likelihood t fit to 5-10 values has no information on its df and collapses to a
    normal (df ~ 1e10) whose tail is far too thin. Instead: the Student-t predictive
    distribution of a new value under a normal model (``PREDICTIVE``), whose df = n - 1 and
    wider scale carry the uncertainty of the sample mean and sd; and, free of any model, the
    share of the runs at or above the threshold with its exact (Clopper-Pearson) 95% interval.

    Returns:
        {"p", "method", "n", "mean", "sd", "df", "scale", "reason", "n_reaching", "share",
        "share_ci95": [low, high]}; "p" (and the predictive's parameters) None, with the reason,
        below ``MIN_CONTROL_RUNS`` values or when they are all equal; the share None without
        values.
    """
    v = _finite(values)
    n, k = len(v), int((v >= threshold).sum())
    out = {"p": None, "method": PREDICTIVE, "n": n, "mean": None, "sd": None, "df": None, "scale": None,
           "reason": None, "n_reaching": k, "share": k / n if n else None, "share_ci95": None}
    if n:
        ci = stats.binomtest(k, n).proportion_ci(0.95, method="exact")
        out["share_ci95"] = [float(ci.low), float(ci.high)]
    if n < MIN_CONTROL_RUNS:
        out["reason"] = f"too few runs (n < {MIN_CONTROL_RUNS})"
        return out
    mean, sd = float(v.mean()), float(v.std(ddof=1))
    if sd == 0:
        out["reason"] = "every run has the same value"
        return out
    scale = sd * math.sqrt(1 + 1 / n)
    out.update(p=float(stats.t.sf((threshold - mean) / scale, n - 1)), mean=mean, sd=sd, df=n - 1, scale=scale)
    return out


def walks_from(task=None) -> float:
    """The fitness from which a body does something on `task` (a name or a task's record entry
    {"name", ...}; default Walker-v0): the fitness of standing still over the whole horizon
    (the control penalty on every control step) plus ``MOVES_BY``. On Walker-v0 this is the
    paper's -4.4; on a task of 1,000 env steps it is -9.4."""
    from voxtaichi.tasks.suite import DEFAULT_TASK, get_task

    name = task["name"] if isinstance(task, dict) else task
    spec = get_task(name or DEFAULT_TASK)
    idle = -spec.control_penalty * -(-spec.horizon // spec.action_repeat)
    return round(idle + MOVES_BY, 9)


def t_support(T, task=None) -> dict | None:
    """None where T can support a finding; otherwise why not, as every analysis that reads T
    reports it (in its JSON as ``t_support``, and first in its sentence).

    T supports a finding when at least ``MIN_WALKING_BODIES`` bodies walk (T >= ``walks_from``
    of the landscape's task, -4.4 on Walker-v0).
    """
    values = np.asarray(T, np.float64)
    threshold = walks_from(task)
    n_walking = int((values >= threshold).sum())
    if n_walking >= MIN_WALKING_BODIES:
        return None
    return {"supported": False, "n_bodies": int(len(values)), "n_walking": n_walking,
            "walks_from": threshold, "min_walking_bodies": MIN_WALKING_BODIES,
            "statement": f"T cannot support this finding: only {n_walking} of {len(values):,} bodies "
                         f"walk (T >= {threshold}; at least {MIN_WALKING_BODIES} are needed to rank "
                         "them), so its numbers rank round-off, not bodies"}
