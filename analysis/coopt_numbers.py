"""The numbers of the co-optimization analyses, as plain dicts and arrays (no plotting), from the
landscape, T (float64 in landscape order) and the records (``analysis.inputs.CooptRecords``),
so tests can hand them in-memory tables.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from analysis import graph as mgraph
from analysis.coopt_queries import body_offspring, champion_groups, per_run_matrix, replay_pool, true_fitness
from analysis.inputs import CooptRecords, newborn
from analysis.landscape import COOPTIMIZERS, Landscape, Update, top_positions
from analysis.landscape_stats import NEAR_OPTIMAL, threshold
from analysis.stats import (MIN_CONTROL_RUNS, PREDICTIVE, bootstrap_band, mann_whitney_pairs,
                            moving_average, predictive_exceed_probability)
from voxtaichi.morphology import bodies_from_ids, format_body


WINDOW = 100


def smoothing_window(n_generations: int) -> int:
    """The moving-average window of a run's curves: the paper's 100 generations, at most a tenth
    of the run (so a 50-generation run is smoothed over 5, and says so)."""
    return max(1, min(WINDOW, int(n_generations) // 10))


TOP_BODIES = 5


def near_optimal(T) -> dict:
    thr = threshold(T, NEAR_OPTIMAL)
    return {"near_optimal_threshold": thr, "n_near_optimal": int((np.asarray(T) >= thr).sum()),
            "global_max": float(np.nanmax(T)), "global_min": float(np.nanmin(T))}


def fitness_summary(fitness: np.ndarray, thr: float, body_ids=None) -> dict:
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


def champions_numbers(landscape: Landscape, T: np.ndarray, champions: pd.DataFrame,
                      g: mgraph.MorphologyGraph | None) -> dict:
    """Run champions against the near-optimal threshold of T, Mann-Whitney U tests between the
    co-optimizers, and each champion's fewest strictly uphill one-cell moves to a local maximum
    of T (None without a graph)."""
    out = {"fitness": "updated landscape T", **near_optimal(T), "algorithms": {}}
    thr = out["near_optimal_threshold"]
    up = mgraph.uphill_steps(g, T) if g is not None else None
    for algorithm, rows in champion_groups(champions, COOPTIMIZERS).items():
        body = rows["body_id"].to_numpy(np.int64)
        summary = fitness_summary(rows["fitness"].to_numpy(np.float64), thr, body)
        t_body = true_fitness(landscape, T, body)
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
        kids = body_offspring(pool, source.name)
        kids = kids.assign(observed=kids["fitness"] - kids["parent_fitness"],
                           true=true_fitness(landscape, T, kids["body_id"]) - true_fitness(landscape, T, kids["parent_body"].astype(np.int64)))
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
            matrix = np.vstack([per_run_matrix(m, value, runs, n_gen) for m, runs, _, _ in parts])
            entry[f"mean_{value}"] = float(np.nanmean(matrix)) if np.isfinite(matrix).any() else None
            smooth = moving_average(matrix, window)
            mean, low, high = bootstrap_band(smooth, n_resamples=n_resamples)
            entry[value] = {"mean": mean, "low": low, "high": high}
        out["algorithms"][algorithm] = entry
    return out


def counterfactual_numbers(landscape: Landscape, T: np.ndarray, records: CooptRecords,
                           check_generations: int = 200, per_run: bool = False) -> dict:
    """Selection accuracy: the share of each generation's new offspring (body and brain
    mutants, not the random ones) whose recorded fate equals its fate when the pool is
    replayed under the algorithm's own rule with every fitness replaced by T(body).

    Returns:
        {"algorithms": {a: {...}}} with per-algorithm lists indexed by generation - 1 (mean over
        runs): ``accuracy``, ``accuracy_body`` (body mutants only), ``recall`` (of the offspring
        the replay keeps, the share actually kept), their overall means ``mean_accuracy``,
        ``mean_accuracy_body``, ``mean_recall``, ``n_runs``, and ``replay_check``
        (generations replayed with the recorded fitness, and how many reproduce the records);
        with ``per_run``, also ``run_accuracy``, ``run_accuracy_body`` and ``run_recall``: each
        run's mean over its generations (the units a test between arms compares).
    """
    out = {"algorithms": {}, "offspring": "made in that generation by a body or brain mutation "
                                          "(survivors of earlier generations and random "
                                          "individuals excluded)"}
    parts: dict[str, list] = {}
    for source, pool in records.pools(*COOPTIMIZERS):
        f_true = true_fitness(landscape, T, pool["body_id"])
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
            matrix = np.vstack([per_run_matrix(per, column, runs, n_gen) for per, runs, _, _ in items])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # generations without offspring
                curve = np.nanmean(matrix, axis=0)
                if per_run:
                    entry[f"run_{key}"] = np.nanmean(matrix, axis=1)
            entry[key] = curve
            entry[f"mean_{key}"] = float(np.nanmean(curve)) if np.isfinite(curve).any() else None
        checked = sum(p[3][0] for p in items)
        entry["replay_check"] = {"generations": checked, "reproduced": sum(p[3][1] for p in items)}
        out["algorithms"][algorithm] = entry
    return out


def morph_only_numbers(T: np.ndarray, champions: pd.DataFrame) -> dict:
    algos = (*COOPTIMIZERS, "morph-only")
    out = {"fitness": "champions' recorded fitness; threshold on T", **near_optimal(T), "algorithms": {}}
    for algorithm, rows in champion_groups(champions, algos).items():
        body = rows["body_id"].to_numpy(np.int64)
        out["algorithms"][algorithm] = {**fitness_summary(rows["fitness"].to_numpy(np.float64),
                                                           out["near_optimal_threshold"], body),
                                        "champion_body_id": body}
    out["mann_whitney"] = mann_whitney_pairs({a: s["champion_fitness"] for a, s in out["algorithms"].items()})
    out["morph_only_vs"] = {t["a"] if t["b"] == "morph-only" else t["b"]: t["p_value"] for t in out["mann_whitney"]
                            if "morph-only" in (t["a"], t["b"])}
    return out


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


def update_numbers(landscape: Landscape, update: Update) -> dict:
    counts = update.counts()
    raised = update.raised
    gain = update.fitness[raised] - landscape.initial[raised]
    return {**counts, "n_bodies": len(landscape),
            "initial_max": float(np.nanmax(landscape.initial)), "updated_max": float(np.nanmax(update.fitness)),
            "mean_gain": float(gain.mean()) if len(gain) else None,
            "max_gain": float(gain.max()) if len(gain) else None,
            **near_optimal(update.fitness)}
