"""Analyses of the landscape as swept (its initial values): ranking, distribution, ruggedness."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np

from analysis import figures, graph as mgraph
from analysis.landscape import Landscape
from analysis.result import Result
from analysis.stats import (MIN_FUNCTIONAL_BODIES, MIN_GROUP_BODIES, MIN_SPEARMAN_BODIES, WALKS_FROM, spearman_to_last,
                            top_fraction_rows, walks_from)

TOP_FRACTIONS = (1.0, 0.5, 0.05, 0.01)
NONFUNCTIONAL_BELOW = WALKS_FROM  # the paper's, on Walker-v0: below -4.4 a body does not locomote
#                                 (other tasks: `analysis.stats.walks_from`)
NEAR_OPTIMAL = 0.7          # min + 0.7 (max - min): the paper's near-optimality threshold
NEAR_OPTIMAL_LOCAL_MAX = 0.85  # "top 15%" of the fitness range, for local maxima


def _key(fraction: float) -> str:
    return f"top_{fraction * 100:g}"


def subset_label(key: str) -> str:
    """A `ranking_numbers` key in words: "all bodies", "top 5%", ..."""
    return "all bodies" if key == _key(1.0) else f"top {key.split('_')[1]}%"


def threshold(values, share: float) -> float:
    """min + share * (max - min) over the finite values."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    return float(v.min() + share * (v.max() - v.min()))


# ------------------------------------------------------------------------------------ ranking
def ranking_numbers(trajectories: np.ndarray, fractions=TOP_FRACTIONS) -> dict:
    """Spearman correlation of each generation's fitness with the final generation's.

    Args:
        trajectories: float (N, G), one row per body; the last column is the final fitness
            that also picks the top fractions.

    Returns:
        {"n_bodies", "n_generations", "fractions", "min_bodies", "n_bodies_in": {key: n},
         "spearman": {key: [G values] or None}, "no_curve_reason": {key: None or why},
         "stays_above_0_9_from": {key: g or None}} (the first generation from which the
        correlation never falls below 0.9: the flat region); keys "top_100", "top_50", "top_5",
        "top_1"; generations counted from 1. A group of fewer than ``MIN_SPEARMAN_BODIES``
        bodies gets no curve (2 bodies can only give +-1) and the reason.
    """
    m = np.asarray(trajectories)
    out = {"n_bodies": int(m.shape[0]), "n_generations": int(m.shape[1]), "fractions": list(fractions),
           "min_bodies": MIN_SPEARMAN_BODIES, "n_bodies_in": {}, "spearman": {}, "no_curve_reason": {},
           "stays_above_0_9_from": {}}
    for fraction in fractions:
        rows = top_fraction_rows(m[:, -1], fraction)
        key = _key(fraction)
        out["n_bodies_in"][key] = int(len(rows))
        too_few = len(rows) < MIN_SPEARMAN_BODIES
        out["no_curve_reason"][key] = f"too few bodies (n < {MIN_SPEARMAN_BODIES})" if too_few else None
        out["spearman"][key] = None if too_few else spearman_to_last(m, rows)
        if too_few:
            out["stays_above_0_9_from"][key] = None
            continue
        rho = out["spearman"][key]
        below = np.flatnonzero(~(rho >= 0.9))  # NaN counts as below
        start = int(below[-1]) + 1 if len(below) else 0  # first index of the final run above 0.9
        out["stays_above_0_9_from"][key] = start + 1 if start < len(rho) else None
    return out


def plot_ranking(numbers: dict, path) -> Path:
    plt = figures.pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    x = np.arange(1, numbers["n_generations"] + 1)
    for k, (key, rho) in enumerate(numbers["spearman"].items()):
        pct = key.split("_")[1]
        label = f"top {pct}% ({numbers['n_bodies_in'][key]:,} bodies)"
        if rho is None:  # too few bodies: listed, not drawn
            ax.plot([], [], " ", label=f"{label}: {numbers['no_curve_reason'][key]}, not drawn")
            continue
        ax.plot(x, rho, color=f"C{k}", label=label)
    ax.axhline(0, color="0.6", lw=0.8)
    ax.axhline(1, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel("generation of controller optimization")
    ax.set_ylabel("Spearman correlation with the final generation")
    low = min([-0.25] + [float(np.nanmin(r)) - 0.05 for r in numbers["spearman"].values()
                         if r is not None and np.isfinite(r).any()])
    ax.set_ylim(low, 1.05)
    ax.set_title("Ranking of bodies during controller optimization")
    ax.legend(title="bodies ranked (by final fitness)", fontsize=8, title_fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return figures.save(fig, path)


def ranking(landscape: Landscape, out_dir) -> Result:
    numbers = ranking_numbers(landscape.load_trajectories())
    path = plot_ranking(numbers, Path(out_dir) / "ranking.png")
    return Result("ranking", numbers, [path], ranking_text(numbers))


def ranking_text(numbers: dict) -> str:
    """The flat region of each group with a curve; the groups too small for one, by name."""
    settled, why = numbers["stays_above_0_9_from"], numbers.get("no_curve_reason", {})
    curves = [k for k in settled if why.get(k) is None]
    text = ("How consistent each generation's ranking of bodies is with the final one, over all bodies "
            "and the best 50/5/1%: ")
    if curves:
        text += ("the correlation stays at or above 0.9 from generation "
                 + ", ".join(f"{settled[k] if settled[k] is not None else 'never'} ({k.replace('_', ' ')}%)"
                             for k in curves) + f" of {numbers['n_generations']}")
    few = [f"{k.replace('_', ' ')}% ({numbers['n_bodies_in'][k]:,} bodies)" for k in settled if why.get(k)]
    if few:
        text += (("; " if curves else "") + ", ".join(few)
                 + f": too few bodies for a Spearman curve (n < {numbers['min_bodies']})")
    return text + "."


# ------------------------------------------------------------------------------- distribution
def _group_stats(values: np.ndarray) -> dict:
    v = values[np.isfinite(values)]
    if not len(v):
        return {"count": 0}
    q25, median, q75 = np.percentile(v, [25, 50, 75])
    return {"count": int(len(v)), "mean": float(v.mean()), "median": float(median), "q25": float(q25),
            "q75": float(q75), "min": float(v.min()), "max": float(v.max())}


def share_groups(n_active, n_passive) -> tuple[list[str], np.ndarray]:
    """Bodies grouped by their actuators' share of all voxels, as exact fractions.

    Returns:
        (labels "a/b" in ascending order of the share, int64 (N,) each body's group index).
    """
    a = np.asarray(n_active, np.int64)
    v = a + np.asarray(n_passive, np.int64)
    g = np.gcd(a, v)
    num, den = a // g, v // g
    base = int(den.max(initial=1)) + 1
    keys, group = np.unique(num * base + den, return_inverse=True)
    pairs = np.stack([keys // base, keys % base], 1)
    order = np.argsort(pairs[:, 0] / pairs[:, 1], kind="stable")
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    return [f"{n}/{d}" for n, d in pairs[order]], rank[group.reshape(-1)]


def distribution_numbers(fitness, n_active, n_passive, bins: int = 60,
                         nonfunctional_below: float = NONFUNCTIONAL_BELOW) -> dict:
    """Histogram of the fitness; its statistics by actuator count and by actuator share.
    Bodies below `nonfunctional_below` (the task's `walks_from`) hardly move.

    Returns:
        {"n_bodies", "min", "max", "mean", "median", "nonfunctional_below", "n_nonfunctional",
         "functional": stats of the bodies at or above it, "histogram": {"edges", "counts"},
         "by_n_active": {count: stats}, "by_active_share": {"a/b": stats},
         "actuators_decide": ``actuators_decide``} where stats are count, mean, median, q25,
         q75, min, max.
    """
    f = np.asarray(fitness, np.float64)
    n_active, n_passive = np.asarray(n_active), np.asarray(n_passive)
    finite = f[np.isfinite(f)]
    counts, edges = np.histogram(finite, bins=bins)
    labels, group = share_groups(n_active, n_passive)
    out = {"n_bodies": int(len(f)), "min": float(finite.min()), "max": float(finite.max()),
           "mean": float(finite.mean()), "median": float(np.median(finite)),
           "nonfunctional_below": nonfunctional_below,
           "n_nonfunctional": int((finite < nonfunctional_below).sum()),
           "functional": _group_stats(finite[finite >= nonfunctional_below]),
           "histogram": {"edges": edges, "counts": counts},
           "by_n_active": {int(a): _group_stats(f[n_active == a]) for a in np.unique(n_active)},
           "by_active_share": {label: _group_stats(f[group == k]) for k, label in enumerate(labels)}}
    out["actuators_decide"] = actuators_decide(f, n_active, group, labels, nonfunctional_below)
    return out


IQR_RULE = "the interquartile ranges of all groups of at least MIN_GROUP_BODIES functional bodies overlap"


def actuators_decide(fitness, n_active, share_group, share_labels,
                     nonfunctional_below: float = NONFUNCTIONAL_BELOW) -> dict:
    """Does the number, or the share, of actuators decide a functional body's fitness?

    The paper's "neither decides (wide groups)" is read as: among the bodies at or above
    `nonfunctional_below`, the middle halves of the groups overlap (``IQR_RULE``), so knowing
    the group does not place a body above or below another group's typical body. It is only
    judged with at least ``MIN_FUNCTIONAL_BODIES`` functional bodies and two groups of at least
    ``MIN_GROUP_BODIES``; otherwise the reason is given.

    Returns:
        {"rule", "min_functional_bodies", "min_group_bodies", "n_functional",
         "by_n_active" and "by_active_share": {"groups_used": {label: n}, "overlap": bool or
         None, "reason": None or why}}.
    """
    f = np.asarray(fitness, np.float64)
    ok = np.isfinite(f) & (f >= nonfunctional_below)
    n_active, share_group = np.asarray(n_active)[ok], np.asarray(share_group)[ok]
    by_count = {str(int(a)): f[ok][n_active == a] for a in np.unique(n_active)}
    by_share = {label: f[ok][share_group == k] for k, label in enumerate(share_labels)}
    n = int(ok.sum())
    return {"rule": IQR_RULE.replace("MIN_GROUP_BODIES", str(MIN_GROUP_BODIES)),
            "min_functional_bodies": MIN_FUNCTIONAL_BODIES, "min_group_bodies": MIN_GROUP_BODIES,
            "n_functional": n, "by_n_active": _iqr_overlap(by_count, n), "by_active_share": _iqr_overlap(by_share, n)}


def _iqr_overlap(groups: dict[str, np.ndarray], n_functional: int) -> dict:
    used = {k: v for k, v in groups.items() if len(v) >= MIN_GROUP_BODIES}
    out = {"groups_used": {k: int(len(v)) for k, v in used.items()}, "overlap": None, "reason": None}
    if n_functional < MIN_FUNCTIONAL_BODIES:
        out["reason"] = f"too few functional bodies ({n_functional} < {MIN_FUNCTIONAL_BODIES})"
    elif len(used) < 2:
        out["reason"] = f"fewer than 2 groups of at least {MIN_GROUP_BODIES} functional bodies"
    else:
        low = max(np.percentile(v, 25) for v in used.values())
        high = min(np.percentile(v, 75) for v in used.values())
        out["overlap"] = bool(low <= high)
    return out


def actuators_text(decide: dict) -> str:
    """The sentence on actuators and fitness, or why the data cannot support one."""
    parts = {"number": decide["by_n_active"], "share": decide["by_active_share"]}
    if decide["n_functional"] < decide["min_functional_bodies"]:
        return (f"Whether the number or the share of actuators decides fitness the data cannot say: "
                f"{decide['n_functional']} functional bodies (at least {decide['min_functional_bodies']} needed).")
    if all(p["overlap"] for p in parts.values()):
        return f"Neither the number nor the share of actuators decides fitness: {decide['rule']}."
    said = []
    for name, p in parts.items():
        if p["overlap"] is None:
            said.append(f"whether the {name} of actuators decides fitness the data cannot say ({p['reason']})")
        else:
            groups = f"{len(p['groups_used'])} groups of at least {decide['min_group_bodies']} functional bodies"
            said.append(f"the {name} of actuators does not decide fitness (the interquartile ranges of its "
                        f"{groups} overlap)" if p["overlap"] else
                        f"the {name} of actuators separates fitness (the interquartile ranges of its {groups} "
                        "do not all overlap)")
    text = "; ".join(said)
    return text[:1].upper() + text[1:] + "."


def plot_distribution(numbers: dict, path, measure: str = "as swept") -> Path:
    plt = figures.pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    edges, counts = np.asarray(numbers["histogram"]["edges"]), np.asarray(numbers["histogram"]["counts"])
    ax.bar(edges[:-1], counts, width=np.diff(edges), align="edge", color="#56B4E9", edgecolor="#2a475e", lw=0.4)
    below = numbers["nonfunctional_below"]
    ax.axvline(below, color="k", ls="--", lw=1,
               label=f"{below}: below, bodies hardly move ({numbers['n_nonfunctional']:,})")
    func = numbers["functional"]
    if func.get("count"):
        ax.axvline(func["mean"], color="#D55E00", lw=1.2, label=f"mean above it {func['mean']:.2f}")
        ax.axvline(func["median"], color="#009E73", lw=1.2, ls="-.", label=f"median above it {func['median']:.2f}")
    ax.axvline(numbers["max"], color="#CC79A7", lw=1.2, ls=":", label=f"best body {numbers['max']:.2f}")
    ax.set_xlabel(figures.FITNESS)
    ax.set_ylabel("number of bodies")
    ax.set_title(f"Fitness of all {numbers['n_bodies']:,} bodies ({measure})")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return figures.save(fig, path)


def plot_by_actuators(fitness, n_active, n_passive, numbers: dict, path) -> Path:
    plt = figures.pyplot()
    f = np.asarray(fitness, np.float64)
    n_active, n_passive = np.asarray(n_active), np.asarray(n_passive)
    labels, group = share_groups(n_active, n_passive)
    by_count = {str(a): f[n_active == int(a)] for a in numbers["by_n_active"]}
    by_share = {f"{100 * float(Fraction(label)):.0f}%": f[group == k] for k, label in enumerate(labels)}
    fig, axes = plt.subplots(2, 1, figsize=(max(7, 0.38 * len(by_share) + 2), 7.5))
    for ax, groups, xlabel in ((axes[0], by_count, "number of actuator voxels"),
                               (axes[1], by_share, "actuator voxels as a share of all voxels")):
        figures.distributions(ax, groups, mark="max", violin_color="#56B4E9", widths=0.8, max_points=400,
                              max_kde=3_000, dot_size=3)
        ax.scatter([], [], marker="_", s=80, color="#D55E00", label="best of group")
        ax.legend(fontsize=7, loc="lower right")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(figures.FITNESS)
        ax.grid(axis="y", alpha=0.3)
        counts = [len(v) for v in groups.values()]
        for i, n in enumerate(counts):
            ax.text(i, 1.0, f"{n:,}", transform=ax.get_xaxis_transform(), ha="center", va="bottom",
                    fontsize=7 if len(counts) <= 12 else 5.5,
                    color="0.4")
    if len(by_share) > 10:
        axes[1].tick_params(axis="x", labelrotation=60, labelsize=7)
    axes[0].set_title("Fitness by actuator count (top) and share (bottom); numbers: bodies per group",
                      fontsize=10, pad=14)
    fig.tight_layout()
    return figures.save(fig, path)


def distribution(landscape: Landscape, out_dir) -> Result:
    f, a, p = landscape.initial, landscape.n_active, landscape.n_passive
    numbers = distribution_numbers(f, a, p, nonfunctional_below=walks_from(landscape.task))
    out_dir = Path(out_dir)
    paths = [plot_distribution(numbers, out_dir / "distribution.png", landscape.measure),
             plot_by_actuators(f, a, p, numbers, out_dir / "distribution-by-actuators.png")]
    func = numbers["functional"]
    rest = {0: "none moves more", 1: f"the one that does has {func.get('mean', 0):.2f}"}.get(
        func["count"], f"the rest have mean {func.get('mean', 0):.2f} and median {func.get('median', 0):.2f}")
    summary = (f"Fitness of every body {landscape.measure}: {numbers['n_nonfunctional']:,} of {numbers['n_bodies']:,} "
               f"hardly move (below {numbers['nonfunctional_below']}); {rest}; the best is {numbers['max']:.2f}. "
               + actuators_text(numbers["actuators_decide"]))
    return Result("distribution", numbers, paths, summary)


# -------------------------------------------------------------------------------- ruggedness
def ruggedness_numbers(g: mgraph.MorphologyGraph, fitness, measure: str = "as swept") -> tuple[dict, dict]:
    """Local maxima and mean BFS distances on the morphology graph.

    Args:
        g: the grid's graph.
        fitness: float (N,) in node order.
        measure: what the fitness is (`Landscape.measure`), as the numbers and figure say.

    Returns:
        (numbers, distances): numbers has the keys of issue 12 (``n_local_maxima``,
        ``mean_distance_to_nearest_local_max``, ``mean_distance_to_global_max``,
        ``mean_distance_to_near_optimal_local_max``, ``near_optimal_local_max_threshold``,
        ``near_optimal_threshold``, ``n_near_optimal``) and more; distances maps the three
        targets to int64 (N,) arrays (-1: unreachable). Means are over the bodies that reach
        the target (all of them on a connected graph).
    """
    f = np.asarray(fitness, np.float64)
    fmax, fmin = np.nanmax(f), np.nanmin(f)
    lm = mgraph.local_maxima(g, f)
    lm_threshold = threshold(f, NEAR_OPTIMAL_LOCAL_MAX)
    near_lm = lm & (f >= lm_threshold)
    glob = f == fmax
    distances = {"nearest_local_max": mgraph.bfs_distances(g, lm),
                 "global_max": mgraph.bfs_distances(g, glob),
                 "near_optimal_local_max": mgraph.bfs_distances(g, near_lm)}

    def mean(d):
        ok = d >= 0
        return float(d[ok].mean()) if ok.any() else None

    best = np.flatnonzero(glob)
    numbers = {"n_bodies": g.n_nodes, "n_edges_directed": g.n_edges,
               "mean_degree": float(g.n_edges / max(g.n_nodes, 1)), "fitness": f"initial ({measure})",
               "min": float(fmin), "max": float(fmax),
               "global_max_ids": g.ids[best].tolist(),
               "n_local_maxima": int(lm.sum()),
               "mean_distance_to_nearest_local_max": mean(distances["nearest_local_max"]),
               "mean_distance_to_global_max": mean(distances["global_max"]),
               "mean_distance_to_near_optimal_local_max": mean(distances["near_optimal_local_max"]),
               "near_optimal_local_max_threshold": lm_threshold,
               "n_near_optimal_local_maxima": int(near_lm.sum()),
               "near_optimal_threshold": threshold(f, NEAR_OPTIMAL),
               "n_near_optimal": int((f >= threshold(f, NEAR_OPTIMAL)).sum()),
               "n_unreachable": {k: int((d < 0).sum()) for k, d in distances.items()},
               "distance_counts": {k: np.bincount(d[d >= 0]).tolist() for k, d in distances.items()}}
    return numbers, distances


def plot_ruggedness(numbers: dict, path, measure: str = "as swept") -> Path:
    plt = figures.pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), sharey=True)
    titles = {"nearest_local_max": (f"nearest local maximum ({numbers['n_local_maxima']:,})",
                                    "mean_distance_to_nearest_local_max"),
              "global_max": ("global maximum", "mean_distance_to_global_max"),
              "near_optimal_local_max": (f"nearest near-optimal local maximum "
                                         f"({numbers['n_near_optimal_local_maxima']:,})",
                                         "mean_distance_to_near_optimal_local_max")}
    for ax, (key, (title, mean_key)) in zip(axes, titles.items()):
        counts = np.asarray(numbers["distance_counts"][key], float)
        share = counts / max(counts.sum(), 1)
        ax.bar(np.arange(len(share)), share * 100, color="#56B4E9", edgecolor="#2a475e")
        mean = numbers[mean_key]
        if mean is not None:
            ax.axvline(mean, color="#D55E00", lw=1.5, label=f"mean {mean:.2f}")
            ax.legend(fontsize=8)
        ax.set_title(f"to the {title}", fontsize=9)
        ax.set_xlabel("one-cell edits (shortest path)")
        ax.xaxis.get_major_locator().set_params(integer=True)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("bodies (%)")
    fig.suptitle(f"Distance of every body to landmarks of the landscape ({numbers['n_bodies']:,} bodies, "
                 f"fitness {measure}; near-optimal local maxima: fitness >= "
                 f"{numbers['near_optimal_local_max_threshold']:.2f})", fontsize=9)
    fig.tight_layout()
    return figures.save(fig, path)


def complete_graph(landscape: Landscape, cache_dir=None) -> mgraph.MorphologyGraph:
    """The landscape's grid graph; its nodes are the landscape's rows, in the same order.

    Raises:
        ValueError: if the landscape lacks some viable bodies of its grid (the graph
            analyses need every body's fitness).
    """
    g = mgraph.morphology_graph(landscape.grid, cache_dir)
    if len(landscape) != g.n_nodes or not np.array_equal(landscape.ids, g.ids):
        raise ValueError(f"the graph analyses need every viable {landscape.grid} body; the landscape has "
                         f"{len(landscape):,} of {g.n_nodes:,}")
    return g


def ruggedness(landscape: Landscape, out_dir, cache_dir=None) -> Result:
    g = complete_graph(landscape, cache_dir)
    numbers, _ = ruggedness_numbers(g, landscape.initial, landscape.measure)
    path = plot_ruggedness(numbers, Path(out_dir) / "ruggedness.png", landscape.measure)
    summary = (f"The morphology graph ({numbers['n_bodies']:,} bodies, one-cell edits) has "
               f"{numbers['n_local_maxima']:,} local maxima; a body is on average "
               f"{numbers['mean_distance_to_nearest_local_max']:.2f} edits from the nearest, "
               f"{numbers['mean_distance_to_global_max']:.2f} from the global maximum and "
               f"{_fmt(numbers['mean_distance_to_near_optimal_local_max'])} from a near-optimal local maximum "
               f"(paper, 3x3: 1.93, 7.08, 5.49).")
    return Result("ruggedness", numbers, [path], summary)


def _fmt(value, spec: str = ".2f") -> str:
    return "n/a" if value is None else format(value, spec)
