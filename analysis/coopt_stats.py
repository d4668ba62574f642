"""Analyses of co-optimization records against the updated landscape T: champions,
fitness-change, counterfactual, morph-only, coop-vs-control, and the landscape update itself.

Every function takes the landscape, T (float64 in landscape order, ``analysis.landscape``) and
the records (``analysis.inputs.CooptRecords``), so tests can hand them in-memory tables.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from analysis import figures, graph as mgraph
from analysis.inputs import CooptRecords, newborn
from analysis.landscape import COOPTIMIZERS, Landscape, Update, top_positions
from analysis.landscape_stats import NEAR_OPTIMAL, complete_graph, threshold
from analysis.result import Result
from analysis.stats import (MIN_CONTROL_RUNS, MIN_RUNS_PER_GROUP, PREDICTIVE, bootstrap_band, mann_whitney_pairs,
                            moving_average, p_text, predictive_exceed_probability, probability_text)
from evo.coopt_records import lineage
from evo.selection import coopt_select, map_elites_select, selected_mask
from voxtaichi.morphology import bodies_from_ids, format_body

WINDOW = 100


def smoothing_window(n_generations: int) -> int:
    """The moving-average window of a run's curves: the paper's 100 generations, at most a tenth
    of the run (so a 50-generation run is smoothed over 5, and says so)."""
    return max(1, min(WINDOW, int(n_generations) // 10))
TOP_BODIES = 5


def _t(landscape: Landscape, T: np.ndarray, body_ids) -> np.ndarray:
    return T[landscape.index_of(body_ids)]


def _near_optimal(T) -> dict:
    thr = threshold(T, NEAR_OPTIMAL)
    return {"near_optimal_threshold": thr, "n_near_optimal": int((np.asarray(T) >= thr).sum()),
            "global_max": float(np.nanmax(T)), "global_min": float(np.nanmin(T))}


def _champion_groups(champions: pd.DataFrame, algorithms) -> dict[str, pd.DataFrame]:
    champions = champions.sort_values(["source", "run"], kind="stable")
    return {a: champions[champions["algorithm"] == a] for a in algorithms
            if (champions["algorithm"] == a).any()}


def _fitness_summary(fitness: np.ndarray, thr: float, body_ids=None) -> dict:
    """Champion statistics; ``n_distinct_fitness`` (and ``n_distinct_bodies``) say when a group
    is constant, which its mean and median alone hide."""
    f = np.asarray(fitness, np.float64)
    finite = f[np.isfinite(f)]
    out = {"n_runs": int(len(f)), "champion_fitness": f,
           "mean": float(finite.mean()) if len(finite) else None,
           "median": float(np.median(finite)) if len(finite) else None,
           "max": float(finite.max()) if len(finite) else None,
           "n_reaching_near_optimal": int((f >= thr).sum()),
           "n_distinct_fitness": int(len(np.unique(finite))),
           "all_same_fitness": bool(len(finite) > 1 and np.all(finite == finite[0]))}
    if body_ids is not None:
        out["n_distinct_bodies"] = int(len(np.unique(np.asarray(body_ids))))
    return out


def _constant_text(algorithm: str, s: dict) -> str:
    """'every MIP run ended on the same body (id 618, fitness -1.70)' for a constant group."""
    value = f"fitness {s['max']:.2f}"
    if s.get("n_distinct_bodies") == 1 and len(s.get("champion_body_id", [])):
        return (f"every {figures.label(algorithm)} run ended on the same body "
                f"(id {int(s['champion_body_id'][0])}, {value})")
    return f"every {figures.label(algorithm)} run's champion has the same {value}"


def _test_text(test: dict, groups: dict) -> str:
    """One Mann-Whitney pair as printed: its p with the method, how many of the other group
    lie below a constant group's value, or why it was not tested."""
    pair = f"{figures.label(test['a'])}–{figures.label(test['b'])}"
    if test["p_value"] is None:
        return f"{pair} not tested: {test['reason']}"
    text = f"{pair} {p_text(test['p_value'])} ({test['method']})"
    for const in test["constant"][:1]:
        other = test["b"] if const == test["a"] else test["a"]
        v = np.asarray(groups[other], float)
        value = np.asarray(groups[const], float)[0]
        text += (f", {int((v < value).sum())} of {len(v)} {figures.label(other)} champions below "
                 f"{figures.label(const)}'s single value and {int((v > value).sum())} above")
    return text


def _tests_text(numbers: dict) -> str:
    """The champions' Mann-Whitney tests as printed, constant groups named first."""
    algorithms = numbers["algorithms"]
    groups = {a: s["champion_fitness"] for a, s in algorithms.items()}
    constant = [_constant_text(a, s) for a, s in algorithms.items() if s["all_same_fitness"]]
    lead = "; ".join(constant) + ". " if constant else ""
    lead = lead[:1].upper() + lead[1:]
    tests = "; ".join(_test_text(t, groups) for t in numbers["mann_whitney"])
    return lead + (f"Mann-Whitney U (two-sided; exact permutation p for small groups, else tie-corrected "
                   f"normal approximation; at least {MIN_RUNS_PER_GROUP} runs a group): {tests}." if tests else "")


def _violins(groups: dict, tests: list[dict], thr: float, title: str, path, ylabel=figures.FITNESS) -> Path:
    plt = figures.pyplot()
    fig, ax = plt.subplots(figsize=(1.9 * len(groups) + 2.5, 4.6))
    constant = {k for k, v in groups.items() if len(v) > 1 and np.all(np.asarray(v) == np.asarray(v)[0])}
    figures.distributions(ax, groups, figures.COLORS, {k: figures.label(k) + (
        f"\n(all {len(groups[k])} runs: one value)" if k in constant else "") for k in groups})
    ax.axhline(thr, color="k", ls=(0, (5, 4)), lw=1, label=f"near-optimal threshold {thr:.2f}")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    figures.significance_bars(ax, tests, list(groups))
    handles = [ax.get_legend_handles_labels()[0][0],
               plt.Line2D([], [], marker="x", ls="", color="#850e00", label="mean"),
               plt.Line2D([], [], marker="o", ls="", color="0.3", label="one run's champion", ms=4)]
    ax.legend(handles=handles, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, frameon=False)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return figures.save(fig, path)


# ---------------------------------------------------------------------------------- champions
def champions_numbers(landscape: Landscape, T: np.ndarray, champions: pd.DataFrame,
                      g: mgraph.MorphologyGraph | None) -> dict:
    """Run champions against the near-optimal threshold of T, Mann-Whitney U tests between the
    co-optimizers, and each champion's fewest strictly uphill one-cell moves to a local maximum
    of T (None without a graph)."""
    out = {"fitness": "updated landscape T", **_near_optimal(T), "algorithms": {}}
    thr = out["near_optimal_threshold"]
    up = mgraph.uphill_steps(g, T) if g is not None else None
    for algorithm, rows in _champion_groups(champions, COOPTIMIZERS).items():
        body = rows["body_id"].to_numpy(np.int64)
        summary = _fitness_summary(rows["fitness"].to_numpy(np.float64), thr, body)
        t_body = _t(landscape, T, body)
        summary.update(champion_body_id=body, champion_source=rows["source"].to_numpy(),
                       champion_run=rows["run"].to_numpy(), champion_true_fitness=t_body,
                       n_reaching_near_optimal_by_true_fitness=int((t_body >= thr).sum()))
        if up is not None:
            nodes = g.index_of(body)
            steps = up[nodes]
            summary.update(uphill_steps_to_local_max=steps, n_local_maxima=int((steps == 0).sum()),
                           n_not_local_maxima=int((steps > 0).sum()),
                           steepest_ascent_steps=mgraph.steepest_ascent_steps(g, T, nodes))
        out["algorithms"][algorithm] = summary
    out["mann_whitney"] = mann_whitney_pairs({a: s["champion_fitness"] for a, s in out["algorithms"].items()})
    return out


def plot_champion_local_maxima(numbers: dict, path) -> Path:
    plt = figures.pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    algos = list(numbers["algorithms"])
    for k, algorithm in enumerate(algos):
        s = numbers["algorithms"][algorithm]
        offset = (k - (len(algos) - 1) / 2) * 0.12
        ax.scatter(s["champion_fitness"], np.asarray(s["uphill_steps_to_local_max"]) + offset, s=24, alpha=0.55,
                   color=figures.COLORS[algorithm],
                   label=f"{figures.label(algorithm)}: {s['n_local_maxima']} of {s['n_runs']} at a local maximum")
    ax.axvline(numbers["near_optimal_threshold"], color="k", ls=(0, (5, 4)), lw=1, label="near-optimal threshold")
    ax.set_xlabel("run champion's " + figures.FITNESS)
    ax.set_ylabel("fewest uphill one-cell moves\nto a local maximum of T")
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.set_title("Are run champions local maxima of the morphology space? (0 = yes; "
                 "algorithms offset vertically)", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return figures.save(fig, path)


def champions(landscape: Landscape, T: np.ndarray, records: CooptRecords, out_dir, cache_dir=None) -> Result:
    g = complete_graph(landscape, cache_dir)
    numbers = champions_numbers(landscape, T, records.champions(), g)
    if not numbers["algorithms"]:
        raise ValueError("no afpo, map-elites or mip records among --runs")
    out_dir = Path(out_dir)
    groups = {a: s["champion_fitness"] for a, s in numbers["algorithms"].items()}
    reach = ", ".join(f"{figures.label(a)} {s['n_reaching_near_optimal']} of {s['n_runs']}"
                      for a, s in numbers["algorithms"].items())
    paths = [_violins(groups, numbers["mann_whitney"], numbers["near_optimal_threshold"],
                      f"Run champions (reaching the threshold: {reach})", out_dir / "champions.png"),
             plot_champion_local_maxima(numbers, out_dir / "champions-local-maxima.png")]
    lm = ", ".join(f"{figures.label(a)} {s['n_local_maxima']}" for a, s in numbers["algorithms"].items())
    summary = (f"Run champions' fitness against the near-optimal threshold {numbers['near_optimal_threshold']:.2f} "
               f"of the updated landscape ({numbers['n_near_optimal']:,} bodies reach it); runs reaching it: {reach}. "
               f"Champions that are local maxima of the morphology space: {lm}. {_tests_text(numbers)} "
               "Stars mark p < 0.05 / 0.01 / 0.001.")
    return Result("champions", numbers, paths, summary)


# ----------------------------------------------------------------------------- fitness change
def _per_run_matrix(frame: pd.DataFrame, value: str, runs: list, n_generations: int) -> np.ndarray:
    """(len(runs), n_generations) of frame[value] per (run key, generation >= 1); NaN gaps."""
    out = np.full((len(runs), n_generations), np.nan)
    if len(frame):
        row = pd.Index(runs).get_indexer(list(zip(frame["source"], frame["run"])))
        out[row, frame["generation"].to_numpy(np.int64) - 1] = frame[value].to_numpy(np.float64)
    return out


def fitness_change_numbers(landscape: Landscape, T: np.ndarray, records: CooptRecords,
                           window: int | None = None, n_resamples: int = 1000) -> dict:
    """Mean fitness change of each generation's new body-mutation offspring per run, observed
    (child - parent, as recorded) and in T (T(child body) - T(parent body)); a trailing
    ``window``-generation moving average per run (default ``smoothing_window``); then the mean
    over runs with a 95% BCa bootstrap band. Non-finite observed fitness (failed evaluations)
    is left out."""
    out = {"window": window, "algorithms": {}}
    per_algorithm: dict[str, list] = {}
    for source, pool in records.pools(*COOPTIMIZERS):
        parents = pool.drop_duplicates(["run", "uid"])[["run", "uid", "fitness", "body_id"]]
        parents.columns = ["run", "parent_uid", "parent_fitness", "parent_body"]
        kids = pool[(pool["mutation"] == "body") & (pool["generation"] >= 1) & newborn(pool)]
        kids = kids.merge(parents, on=["run", "parent_uid"], how="left", validate="many_to_one")
        if kids["parent_body"].isna().any():
            raise ValueError(f"{source.name}: body-mutation offspring whose parent is not in the pool table")
        kids = kids.assign(observed=kids["fitness"] - kids["parent_fitness"],
                           true=_t(landscape, T, kids["body_id"]) - _t(landscape, T, kids["parent_body"].astype(np.int64)))
        kids.loc[~np.isfinite(kids["observed"]), "observed"] = np.nan
        means = kids.groupby(["run", "generation"], as_index=False)[["observed", "true"]].mean()
        means.insert(0, "source", source.index)
        n_gen = int(pool["generation"].max())
        runs = [(source.index, int(r)) for r in sorted(pool["run"].unique())]
        per_algorithm.setdefault(source.algorithm, []).append((means, runs, n_gen, len(kids)))
    if window is None:
        window = smoothing_window(max((p[2] for parts in per_algorithm.values() for p in parts), default=0))
    out["window"] = window
    for algorithm, parts in per_algorithm.items():
        n_gen = max(p[2] for p in parts)
        entry = {"n_runs": sum(len(p[1]) for p in parts), "n_generations": n_gen,
                 "n_body_offspring": int(sum(p[3] for p in parts))}
        for value in ("observed", "true"):
            matrix = np.vstack([_per_run_matrix(m, value, runs, n_gen) for m, runs, _, _ in parts])
            entry[f"mean_{value}"] = float(np.nanmean(matrix)) if np.isfinite(matrix).any() else None
            smooth = moving_average(matrix, window)
            mean, low, high = bootstrap_band(smooth, n_resamples=n_resamples)
            entry[value] = {"mean": mean, "low": low, "high": high}
        out["algorithms"][algorithm] = entry
    return out


def plot_fitness_change(numbers: dict, path) -> Path:
    plt = figures.pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.6))
    for algorithm, entry in numbers["algorithms"].items():
        x = np.arange(1, entry["n_generations"] + 1)
        color = figures.COLORS[algorithm]
        for value, ls, suffix in (("observed", "-", " (observed)"), ("true", "--", "* (in T)")):
            curve = entry[value]
            ax.plot(x, curve["mean"], color=color, ls=ls, label=figures.label(algorithm) + suffix)
            ax.fill_between(x, curve["low"], curve["high"], color=color, alpha=0.18, lw=0)
    ax.axhline(0, color="0.5", lw=0.8)
    ax.set_xlabel("generation")
    ax.set_ylabel("mean fitness change of body-mutation\noffspring (child - parent)")
    ax.set_title(f"Fitness change by body mutation: observed (solid) vs in the landscape T (dashed)\n"
                 f"mean over runs of each run's {numbers['window']}-generation moving average, "
                 f"95% bootstrap band", fontsize=9)
    ax.legend(fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return figures.save(fig, path)


def fitness_change(landscape, T, records: CooptRecords, out_dir, window: int | None = None) -> Result:
    numbers = fitness_change_numbers(landscape, T, records, window)
    if not numbers["algorithms"]:
        raise ValueError("no afpo, map-elites or mip records among --runs")
    path = plot_fitness_change(numbers, Path(out_dir) / "fitness-change.png")
    parts = "; ".join(f"{figures.label(a)} {e['mean_observed']:.2f} observed vs {e['mean_true']:.2f} in T"
                      for a, e in numbers["algorithms"].items()
                      if e["mean_observed"] is not None and e["mean_true"] is not None)
    summary = ("Mean fitness change when an offspring is made by a body mutation, as observed and as the "
               f"landscape's difference between the two bodies (overall means: {parts}); observed below T "
               "means new bodies are undervalued.")
    return Result("fitness-change", numbers, [path], summary)


# ----------------------------------------------------------------------------- counterfactual
def _replay(algorithm: str, fitness, age, cell, n_keep: int, n_elites: int, n_cells: int) -> np.ndarray:
    if algorithm == "map-elites":
        return selected_mask(map_elites_select(cell, fitness, n_cells, n_elites), len(fitness))
    return selected_mask(coopt_select(fitness, age, n_keep), len(fitness))


def replay_pool(algorithm: str, pool: pd.DataFrame, fitness: np.ndarray, check_generations: int = 0):
    """Replays every selection of a pool table (generations >= 1) with other fitness values.

    Args:
        algorithm: afpo, mip (``coopt_select``, keeping as many as were kept) or map-elites
            (``map_elites_select``; the incumbents are the members kept in generation g-1 and
            must be the pool's first rows).
        pool: a checked pool table (``analysis.inputs.check_pool``), sorted by run,
            generation, slot.
        fitness: float64 (len(pool),) the fitness to select on.
        check_generations: also replay generations 1..this with the recorded fitness and count
            the generations whose replay reproduces the recorded ``selected`` flags.

    Returns:
        (replayed, checks): bool (len(pool),) replayed fates (generation-0 rows copy the
        recorded flag); checks = (generations checked, generations reproduced).

    Raises:
        ValueError: if MAP-Elites incumbents are not the first rows of their pool.
    """
    run = pool["run"].to_numpy(np.int64)
    gen = pool["generation"].to_numpy(np.int64)
    uid = pool["uid"].to_numpy(np.int64)
    age = pool["age"].to_numpy(np.int64)
    cell = pool["cell"].to_numpy(np.int64)
    recorded_f = pool["fitness"].to_numpy(np.float64)
    selected = pool["selected"].to_numpy(bool)
    fitness = np.asarray(fitness, np.float64)
    n_cells = int(cell.max()) + 1 if len(cell) else 0
    replayed = selected.copy()
    starts = np.flatnonzero(np.r_[True, (run[1:] != run[:-1]) | (gen[1:] != gen[:-1])])
    ends = np.r_[starts[1:], len(pool)]
    checked = reproduced = 0
    previous = None  # (run, generation, uids kept)
    for lo, hi in zip(starts, ends):
        r, g = run[lo], gen[lo]
        kept_before = previous[2] if previous is not None and previous[0] == r and previous[1] == g - 1 else None
        previous = (r, g, uid[lo:hi][selected[lo:hi]])
        if g < 1:
            continue
        n_elites = 0
        if algorithm == "map-elites":
            if kept_before is None:
                raise ValueError(f"run {r}: generation {g - 1} is missing, so generation {g}'s elites are unknown")
            n_elites = len(kept_before)
            if set(uid[lo:lo + n_elites].tolist()) != set(kept_before.tolist()):
                raise ValueError(f"run {r}, generation {g}: the first {n_elites} pool rows are not the "
                                 f"elites kept in generation {g - 1}")
        n_keep = int(selected[lo:hi].sum())
        replayed[lo:hi] = _replay(algorithm, fitness[lo:hi], age[lo:hi], cell[lo:hi], n_keep, n_elites, n_cells)
        if g <= check_generations:
            checked += 1
            same = _replay(algorithm, recorded_f[lo:hi], age[lo:hi], cell[lo:hi], n_keep, n_elites, n_cells)
            reproduced += bool(np.array_equal(same, selected[lo:hi]))
    return replayed, (checked, reproduced)


def counterfactual_numbers(landscape: Landscape, T: np.ndarray, records: CooptRecords,
                           check_generations: int = 200) -> dict:
    """Selection accuracy: the share of each generation's new offspring (body and brain
    mutants, not the random ones) whose recorded fate equals its fate when the pool is
    replayed under the algorithm's own rule with every fitness replaced by T(body).

    Returns:
        {"algorithms": {a: {...}}} with per-algorithm lists indexed by generation - 1 (mean over
        runs): ``accuracy``, ``accuracy_body`` (body mutants only), ``recall`` (of the offspring
        the replay keeps, the share actually kept), their overall means ``mean_accuracy``,
        ``mean_accuracy_body``, ``mean_recall``, ``n_runs``, and ``replay_check``
        (generations replayed with the recorded fitness, and how many reproduce the records).
    """
    out = {"algorithms": {}, "offspring": "made in that generation by a body or brain mutation "
                                          "(survivors of earlier generations and random "
                                          "individuals excluded)"}
    parts: dict[str, list] = {}
    for source, pool in records.pools(*COOPTIMIZERS):
        f_true = _t(landscape, T, pool["body_id"])
        replayed, checks = replay_pool(source.algorithm, pool, f_true, check_generations)
        frame = pool[["run", "generation", "mutation", "selected"]].assign(replayed=replayed)
        frame = frame[(frame["generation"] >= 1) & frame["mutation"].isin(["body", "brain"])
                      & newborn(pool)]
        same = frame["selected"].to_numpy() == frame["replayed"].to_numpy()
        frame = frame.assign(same=same, same_body=np.where(frame["mutation"] == "body", same, np.nan),
                             kept_if_cf=np.where(frame["replayed"], frame["selected"], np.nan))
        frame["same"] = frame["same"].astype(float)
        per = frame.groupby(["run", "generation"], as_index=False)[["same", "same_body", "kept_if_cf"]].mean()
        per.insert(0, "source", source.index)
        runs = [(source.index, r) for r in sorted(pool["run"].unique())]
        parts.setdefault(source.algorithm, []).append((per, runs, int(pool["generation"].max()), checks))
    for algorithm, items in parts.items():
        n_gen = max(p[2] for p in items)
        entry = {"n_runs": sum(len(p[1]) for p in items), "n_generations": n_gen}
        for column, key in (("same", "accuracy"), ("same_body", "accuracy_body"), ("kept_if_cf", "recall")):
            matrix = np.vstack([_per_run_matrix(per, column, runs, n_gen) for per, runs, _, _ in items])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # generations without offspring
                curve = np.nanmean(matrix, axis=0)
            entry[key] = curve
            entry[f"mean_{key}"] = float(np.nanmean(curve)) if np.isfinite(curve).any() else None
        checked = sum(p[3][0] for p in items)
        entry["replay_check"] = {"generations": checked, "reproduced": sum(p[3][1] for p in items)}
        out["algorithms"][algorithm] = entry
    return out


def plot_counterfactual(numbers: dict, path, window: int | None = None) -> Path:
    if window is None:
        window = smoothing_window(max(e["n_generations"] for e in numbers["algorithms"].values()))
    plt = figures.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, key, title in ((axes[0], "accuracy", "all new offspring (body and brain mutants)"),
                           (axes[1], "accuracy_body", "body-mutation offspring")):
        for algorithm, entry in numbers["algorithms"].items():
            curve = np.asarray(entry[key], float)
            x = np.arange(1, len(curve) + 1)
            mean = entry[f"mean_{key}"]
            ax.plot(x, moving_average(curve, window), color=figures.COLORS[algorithm],
                    label=f"{figures.label(algorithm)} (mean {mean:.2f})" if mean is not None else figures.label(algorithm))
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("generation")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    axes[0].set_ylabel("selection accuracy (share of offspring whose\nfate matches selection on T)")
    fig.suptitle(f"Counterfactual selection on the landscape T: accuracy per generation (mean over runs, "
                 f"{window}-generation moving average)", fontsize=9)
    fig.tight_layout()
    return figures.save(fig, path)


def counterfactual(landscape, T, records: CooptRecords, out_dir, window: int | None = None) -> Result:
    numbers = counterfactual_numbers(landscape, T, records)
    if not numbers["algorithms"]:
        raise ValueError("no afpo, map-elites or mip records among --runs")
    path = plot_counterfactual(numbers, Path(out_dir) / "counterfactual.png", window)
    parts = "; ".join(f"{figures.label(a)} {_f(e['mean_accuracy'])} (body mutants {_f(e['mean_accuracy_body'])})"
                      for a, e in numbers["algorithms"].items())
    summary = ("How often a new offspring's fate (kept or eliminated) matches the fate it would have had if "
               f"selection had seen each body's landscape fitness T: {parts}.")
    return Result("counterfactual", numbers, [path], summary)


def _f(value) -> str:
    return "n/a" if value is None else f"{value:.2f}"


# --------------------------------------------------------------------------------- morph-only
def morph_only_numbers(T: np.ndarray, champions: pd.DataFrame) -> dict:
    algos = (*COOPTIMIZERS, "morph-only")
    out = {"fitness": "champions' recorded fitness; threshold on T", **_near_optimal(T), "algorithms": {}}
    for algorithm, rows in _champion_groups(champions, algos).items():
        body = rows["body_id"].to_numpy(np.int64)
        out["algorithms"][algorithm] = {**_fitness_summary(rows["fitness"].to_numpy(np.float64),
                                                           out["near_optimal_threshold"], body),
                                        "champion_body_id": body}
    out["mann_whitney"] = mann_whitney_pairs({a: s["champion_fitness"] for a, s in out["algorithms"].items()})
    out["morph_only_vs"] = {t["a"] if t["b"] == "morph-only" else t["b"]: t["p_value"] for t in out["mann_whitney"]
                            if "morph-only" in (t["a"], t["b"])}
    return out


def morph_only(landscape, T, records: CooptRecords, out_dir) -> Result:
    numbers = morph_only_numbers(T, records.champions())
    if "morph-only" not in numbers["algorithms"]:
        raise ValueError("no morph-only records among --runs")
    groups = {a: s["champion_fitness"] for a, s in numbers["algorithms"].items()}
    path = _violins(groups, numbers["mann_whitney"], numbers["near_optimal_threshold"],
                    "Run champions: co-optimization vs morphology-only evolution on the landscape",
                    Path(out_dir) / "morph-only.png")
    s = numbers["algorithms"]["morph-only"]
    tests = [t for t in numbers["mann_whitney"] if "morph-only" in (t["a"], t["b"])]
    summary = (f"Morphology-only evolution (fitness read from the landscape) reaches the near-optimal threshold in "
               f"{s['n_reaching_near_optimal']} of {s['n_runs']} runs. "
               + _tests_text({"algorithms": numbers["algorithms"], "mann_whitney": tests}))
    return Result("morph-only", numbers, [path], summary)


# ---------------------------------------------------------------------------- coop vs control
def coop_vs_control_numbers(landscape: Landscape, T: np.ndarray, records: CooptRecords,
                            n_top: int = TOP_BODIES) -> dict:
    """For the n_top bodies of T: the best fitness co-optimization observed for each, the
    control-only champions on it, and P(a control-only run reaches the co-optimized fitness):
    the Student-t predictive probability from those champions and the share that did
    (``analysis.stats.predictive_exceed_probability``: 5 to 10 runs cannot fit a t's df)."""
    order = top_positions(landscape, T, n_top)
    best = records.body_best()
    coop = best[best["algorithm"].isin(COOPTIMIZERS)]
    control = records.champions()
    control = control[control["algorithm"] == "control-only"]
    bodies = []
    for rank, pos in enumerate(order, 1):
        body = int(landscape.ids[pos])
        rows = coop[coop["body_id"] == body].sort_values("best_fitness", ascending=False, kind="stable")
        c = control[control["body_id"] == body]["fitness"].to_numpy(np.float64)
        coop_best = float(rows["best_fitness"].iloc[0]) if len(rows) else None
        fit = predictive_exceed_probability(c, coop_best) if coop_best is not None else {"p": None}
        bodies.append({"rank": rank, "body_id": body, "body": format_body(bodies_from_ids([body], landscape.grid)[0]),
                       "true_fitness": float(T[pos]), "initial_fitness": float(landscape.initial[pos]),
                       "coop_best": coop_best,
                       "coop_algorithm": str(rows["algorithm"].iloc[0]) if len(rows) else None,
                       "control_only_fitness": c, "n_control_runs": int(len(c)),
                       "p_control_reaches": fit["p"], "reason": _no_p_reason(body, c, coop_best, fit),
                       "predictive": {k: fit.get(k) for k in ("df", "mean", "sd", "scale")},
                       "control_reaching": {k: fit.get(k) for k in ("n_reaching", "share", "share_ci95")}})
    n_low = sum(1 for b in bodies if b["p_control_reaches"] is not None and b["p_control_reaches"] < 0.01)
    return {"n_top": n_top, "bodies": bodies, "estimate": PREDICTIVE, "min_control_runs": MIN_CONTROL_RUNS,
            "n_p_below_0_01": n_low, "n_with_control_runs": sum(1 for b in bodies if b["n_control_runs"]),
            "n_with_p": sum(1 for b in bodies if b["p_control_reaches"] is not None),
            "bodies_without_control_runs": [b["body_id"] for b in bodies if not b["n_control_runs"]]}


def _no_p_reason(body: int, control: np.ndarray, coop_best, fit: dict) -> str | None:
    if not len(control):
        return (f"no control-only records for this body among --runs (needs at least {MIN_CONTROL_RUNS}: "
                f"cli.py coopt control-only --morphology {body})")
    if coop_best is None:
        return "no co-optimization run evaluated this body"
    return fit["reason"]


def lineages(records: CooptRecords, body_ids) -> dict[int, dict]:
    """Per body: the lineage of its fittest co-optimized individual and of every control-only
    run champion on it ({"coop": frame or None, "coop_algorithm", "coop_fitness", "control":
    [frames]}). Reads each pool table once."""
    out = {int(b): {"coop": None, "coop_algorithm": None, "coop_fitness": -np.inf, "control": []}
           for b in body_ids}
    for source, pool in records.pools(*COOPTIMIZERS):
        rows = pool[pool["body_id"].isin(list(out)) & np.isfinite(pool["fitness"])]
        best = rows.sort_values("fitness", ascending=False, kind="stable").drop_duplicates("body_id")
        for _, row in best.iterrows():
            item = out[int(row["body_id"])]
            if row["fitness"] > item["coop_fitness"]:
                item.update(coop=lineage(pool, int(row["run"]), int(row["uid"])), coop_algorithm=source.algorithm,
                            coop_fitness=float(row["fitness"]))
    champs = records.champions()
    champs = champs[(champs["algorithm"] == "control-only") & champs["body_id"].isin(list(out))]
    for source, pool in records.pools("control-only"):
        for _, c in champs[champs["source"] == source.index].iterrows():
            out[int(c["body_id"])]["control"].append(lineage(pool, int(c["run"]), int(c["uid"])))
    return out


def plot_coop_vs_control(numbers: dict, grid: str, path) -> Path:
    plt = figures.pyplot()
    bodies = numbers["bodies"]
    fig, ax = plt.subplots(figsize=(1.7 * len(bodies) + 2.5, 5.0))
    x = np.arange(len(bodies))
    rng = np.random.default_rng(0)
    for i, b in enumerate(bodies):
        c = np.asarray(b["control_only_fitness"], float)
        ax.scatter(i + rng.normal(0, 0.05, len(c)), c, s=26, color=figures.COLORS["control-only"], zorder=3,
                   label="control-only run champion" if i == 0 else None)
        if b["coop_best"] is not None:
            ax.scatter([i], [b["coop_best"]], marker="*", s=220, color="k", zorder=4,
                       label="best co-optimized" if i == 0 else None)
        ax.scatter([i], [b["initial_fitness"]], marker="_", s=300, color="0.55", zorder=2, lw=2,
                   label="landscape as swept" if i == 0 else None)
    ax.set_xticks(x)
    ax.set_xticklabels([])
    ax.set_xlim(-0.6, len(bodies) - 0.4)
    figures.bodies_under_ticks(ax, bodies_from_ids([b["body_id"] for b in bodies], grid), x, cell_px=16,
                               labels=[f"#{b['rank']} id {b['body_id']}" for b in bodies])
    top = ax.secondary_xaxis("top")
    top.set_xticks(x)
    top.set_xticklabels([f"P {_p_label(b['p_control_reaches'])}; {b['control_reaching']['n_reaching']} of "
                         f"{b['n_control_runs']} reach it" if b["p_control_reaches"] is not None
                         else f"P: n/a ({b['n_control_runs']} runs)" for b in bodies], fontsize=8)
    top.set_xlabel("P(a new control-only run reaches the co-optimized fitness): Student-t predictive "
                   f"(df = n - 1; at least {MIN_CONTROL_RUNS} runs)", fontsize=8)
    ax.set_ylabel(figures.FITNESS)
    ax.legend(fontsize=8, loc="best")
    ax.grid(axis="y", alpha=0.3)
    ax.set_title(f"The {len(bodies)} best bodies of T (drawn below, best first)", fontsize=9, pad=34)
    fig.tight_layout()
    fig.subplots_adjust(bottom=0.3)
    figures.material_legend(fig)
    return figures.save(fig, path)


def _p_label(p: float) -> str:
    text = probability_text(p)
    return text if text[0] in "<>" else f"= {text}"


def _body_ref(b: dict) -> str:
    return f"#{b['rank']} (id {b['body_id']})"


def coop_vs_control_text(numbers: dict) -> str:
    """What the comparison shows, and which bodies lack the runs it needs."""
    bodies = numbers["bodies"]
    missing = [b for b in bodies if not b["n_control_runs"]]
    head = f"For the {numbers['n_top']} best bodies of T, the best co-optimized fitness (star) against control-only runs"
    if len(missing) == len(bodies):
        ids = ", ".join(str(b["body_id"]) for b in bodies)
        return (f"{head}: none can be compared, because --runs hold no control-only records for any of them; "
                f"the panel needs control-only runs (cli.py coopt control-only --morphology ID, at least "
                f"{MIN_CONTROL_RUNS} each) on bodies {ids}.")
    rated = [b for b in bodies if b["p_control_reaches"] is not None]
    parts = [f"{_body_ref(b)} P {_p_label(b['p_control_reaches'])} "
             f"({b['control_reaching']['n_reaching']} of {b['n_control_runs']} runs reach it)" for b in rated]
    text = f"{head} on the same body (dots). "
    if rated:
        text += ("P(a new control-only run reaches the co-optimized fitness), Student-t predictive from the "
                 f"control-only champions (df = n - 1): {'; '.join(parts)}; P < 0.01 for "
                 f"{numbers['n_p_below_0_01']} of {len(rated)}.")
    unrated = [f"{_body_ref(b)}: {b['reason']}" + (f" ({b['n_control_runs']} runs)" if b["n_control_runs"] else "")
               for b in bodies if b["p_control_reaches"] is None]
    if unrated:
        text += " No probability for " + "; ".join(unrated) + "."
    return text + " The lineage figure traces the best co-optimized individual's ancestry."


def plot_lineages(found: dict, numbers: dict, grid: str, path, max_bodies: int = 20) -> Path | None:
    plt = figures.pyplot()
    rows = [b for b in numbers["bodies"] if found[b["body_id"]]["coop"] is not None]
    if not rows:
        return None
    fig, axes = plt.subplots(len(rows), 2, figsize=(12, 3.3 * len(rows)), squeeze=False,
                             gridspec_kw={"width_ratios": [1.5, 1]})
    for (ax, ax_bodies), b in zip(axes, rows):
        item = found[b["body_id"]]
        for k, ctrl in enumerate(item["control"]):
            ax.plot(ctrl["generation"], ctrl["fitness"], color=figures.COLORS["control-only"], alpha=0.8, lw=1,
                    label="control-only run champions' lineages" if k == 0 else None)
        line = item["coop"]
        color = figures.COLORS[item["coop_algorithm"]]
        ax.plot(line["generation"], line["fitness"], color=color, lw=1.6,
                label=f"best co-optimized lineage ({figures.label(item['coop_algorithm'])})")
        for mutations, marker, mcolor, text in ((("body",), "x", "#1A85FF", "body-mutation ancestor"),
                                                (("brain",), ".", "#D41159", "brain-mutation ancestor"),
                                                (("initial", "random"), "o", "k", "first ancestor (new random)")):
            sel = line["mutation"].isin(mutations).to_numpy()
            ax.scatter(line["generation"][sel], line["fitness"][sel], marker=marker, s=30, zorder=3, label=text,
                       **({"facecolors": "none", "edgecolors": mcolor} if marker == "o" else {"color": mcolor}))
        ax.set_title(f"#{b['rank']} body {b['body_id']} ({b['body']})", fontsize=9)
        ax.set_xlabel("generation (when each ancestor was made)")
        ax.set_ylabel(figures.FITNESS, fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
        trail = line["body_id"].to_numpy(np.int64)
        keep = np.r_[True, trail[1:] != trail[:-1]]
        trail, gens = trail[keep], line["generation"].to_numpy()[keep]
        if len(trail) > max_bodies:
            pick = np.unique(np.linspace(0, len(trail) - 1, max_bodies).round().astype(int))
            trail, gens = trail[pick], gens[pick]
        image = figures.body_image(bodies_from_ids(trail, grid), labels=[f"gen {g}" for g in gens],
                                   n_cols=min(5, len(trail)), cell_px=28)
        ax_bodies.imshow(image, interpolation="nearest")
        width = max(image.shape[1], 4 * 28 * (int(grid[-1]) + 1) + 28)  # a few bodies are not blown up
        ax_bodies.set_xlim(0, width)
        ax_bodies.set_ylim(max(image.shape[0], width * 0.55), 0)
        ax_bodies.set_axis_off()
        ax_bodies.set_title("bodies along the lineage (reading order: first to final)", fontsize=8)
    fig.tight_layout(rect=(0, 0.5 / fig.get_figheight(), 1, 1))
    figures.material_legend(fig)
    return figures.save(fig, path)


def coop_vs_control(landscape, T, records: CooptRecords, out_dir) -> Result:
    numbers = coop_vs_control_numbers(landscape, T, records)
    found = lineages(records, [b["body_id"] for b in numbers["bodies"]])
    out_dir = Path(out_dir)
    paths = [plot_coop_vs_control(numbers, landscape.grid, out_dir / "coop-vs-control.png")]
    lineage_path = plot_lineages(found, numbers, landscape.grid, out_dir / "coop-vs-control-lineage.png")
    if lineage_path is not None:
        paths.append(lineage_path)
    return Result("coop-vs-control", numbers, paths, coop_vs_control_text(numbers))


# ---------------------------------------------------------------------------- landscape update
def update_numbers(landscape: Landscape, update: Update) -> dict:
    counts = update.counts()
    raised = update.raised
    gain = update.fitness[raised] - landscape.initial[raised]
    return {**counts, "n_bodies": len(landscape),
            "initial_max": float(np.nanmax(landscape.initial)), "updated_max": float(np.nanmax(update.fitness)),
            "mean_gain": float(gain.mean()) if len(gain) else None,
            "max_gain": float(gain.max()) if len(gain) else None,
            **_near_optimal(update.fitness)}


def plot_update(landscape: Landscape, update: Update, path) -> Path:
    plt = figures.pyplot()
    fig, ax = plt.subplots(figsize=(6, 5))
    same = np.flatnonzero(~update.raised)
    shown = np.random.default_rng(0).choice(same, min(len(same), 20_000), replace=False)
    ax.scatter(landscape.initial[shown], update.fitness[shown], s=6, color="0.55", alpha=0.5,
               label=f"unchanged ({len(same):,})", edgecolors="none")
    for algorithm in sorted(set(update.algorithm[update.raised].astype(str))):
        sel = update.raised & (update.algorithm == algorithm)
        if sel.any():
            ax.scatter(landscape.initial[sel], update.fitness[sel], s=8, alpha=0.7,
                       color=figures.COLORS.get(algorithm, "#332288"),
                       label=f"raised by {figures.label(algorithm)} ({sel.sum():,})", edgecolors="none")
    lo, hi = np.nanmin(update.fitness), np.nanmax(update.fitness)
    ax.plot([lo, hi], [lo, hi], color="k", lw=0.6, zorder=0)
    ax.set_xlabel("fitness as swept")
    ax.set_ylabel("updated fitness T (best observed)")
    ax.set_title("Landscape update: bodies raised by co-optimization runs", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return figures.save(fig, path)


def landscape_update(landscape: Landscape, update: Update, out_dir) -> Result:
    numbers = update_numbers(landscape, update)
    path = plot_update(landscape, update, Path(out_dir) / "landscape-update.png")
    by = ", ".join(f"{n:,} by {figures.label(a)}" for a, n in numbers["n_updated_by_algorithm"].items())
    summary = (f"The landscape update raises {numbers['n_updated']:,} bodies to the best fitness a co-optimization "
               f"run observed ({by or 'none'}); the best body goes from {numbers['initial_max']:.2f} to "
               f"{numbers['updated_max']:.2f}.")
    return Result("landscape-update", numbers, [path], summary)
