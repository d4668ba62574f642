"""Lifetime learning against none: the co-optimization analyses per arm (an algorithm with or
without ``--learning``), each arm's cost in episodes beside them.

The question (``docs/learning.md``): does training a new body's controller before selection
judges it let co-optimization select for morphological potential? Per arm: counterfactual
accuracy on body mutants (``coopt_numbers.counterfactual_numbers``), the undervaluation of
body mutants (observed fitness change against the change in T, ``fitness_change_numbers``),
how well the fitness selection saw tracks T among body mutants before and after learning
(Spearman), and run champions against the near-optimal threshold of T.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from analysis import figures
from analysis.coopt_numbers import counterfactual_numbers, fitness_change_numbers, fitness_summary, near_optimal
from analysis.coopt_queries import body_offspring, true_fitness
from analysis.inputs import CooptRecords, newborn
from analysis.landscape import COOPTIMIZERS, Landscape
from analysis.result import Result
from analysis.stats import mann_whitney_pairs, p_text

SHOWN_MUTANTS = 4_000  # body mutants drawn per arm (a sample, fixed by seed: the figure only)


def arm_name(manifest: dict) -> str:
    """'afpo' without learning, 'afpo + es:5 lamarckian' with."""
    config = manifest.get("config") or {}
    algorithm = manifest.get("algorithm", config.get("algorithm"))
    learning = config.get("learning")
    if not learning:
        return str(algorithm)
    return f"{algorithm} + {learning['method']}:{learning['steps']} {learning['inheritance']}"


def arms(records: CooptRecords) -> dict[str, CooptRecords]:
    """The co-optimizers' records by arm: each algorithm's plain arm first, then its learning
    arms in the order of --runs."""
    grouped: dict[str, list] = {}
    for source in records.sources:
        if source.algorithm in COOPTIMIZERS:
            grouped.setdefault(arm_name(source.manifest), []).append(source)

    def place(sources) -> tuple[int, bool]:
        return (COOPTIMIZERS.index(sources[0].algorithm),
                bool((sources[0].manifest.get("config") or {}).get("learning")))
    return {a: CooptRecords(s) for a, s in sorted(grouped.items(), key=lambda item: place(item[1]))}


def _body_mutants(landscape: Landscape, T: np.ndarray, pool: pd.DataFrame, what: str) -> pd.DataFrame:
    """Newborn body mutants: T of the body, fitness before learning (the fitness itself when the
    row did not learn), after, and the parent's fitness."""
    kids = body_offspring(pool, what)
    before = kids["fitness_before_learning"] if "fitness_before_learning" in kids else kids["fitness"]
    before = before.where(before.notna(), kids["fitness"])
    return pd.DataFrame({"T": true_fitness(landscape, T, kids["body_id"]), "before": before.to_numpy(),
                         "after": kids["fitness"].to_numpy(), "parent": kids["parent_fitness"].to_numpy()})


def _episodes_per_run(pool: pd.DataFrame) -> pd.Series:
    """Episodes each run spent: the sum of its rows' ``episodes``, or one per newborn row."""
    if "episodes" in pool:
        return pool.groupby("run")["episodes"].sum()
    return pool[newborn(pool)].groupby("run").size()


def _spearman(x: np.ndarray, y: np.ndarray) -> float | None:
    keep = np.isfinite(x) & np.isfinite(y)
    if keep.sum() < 3 or np.ptp(x[keep]) == 0 or np.ptp(y[keep]) == 0:
        return None
    return float(stats.spearmanr(x[keep], y[keep]).statistic)


def learning_numbers(landscape: Landscape, T: np.ndarray, records: CooptRecords) -> dict:
    """Per arm: episodes per run, counterfactual accuracy, fitness change of body mutants
    (observed, before learning, in T), Spearman of observed fitness with T among body mutants
    (before and after learning), and champions against the near-optimal threshold of T."""
    base = near_optimal(T)
    thr = base["near_optimal_threshold"]
    out = {**base, "arms": {}, "shown_mutants": {}}
    for name, sub in arms(records).items():
        algorithm = sub.sources[0].algorithm
        learning = (sub.sources[0].manifest.get("config") or {}).get("learning")
        mutants, episodes = [], []
        for source, pool in sub.pools():
            mutants.append(_body_mutants(landscape, T, pool, source.name))
            episodes.append(_episodes_per_run(pool))
        body = pd.concat(mutants, ignore_index=True)
        spent = pd.concat(episodes).to_numpy(np.int64)
        cf = counterfactual_numbers(landscape, T, sub, per_run=True)["algorithms"][algorithm]
        fc = fitness_change_numbers(landscape, T, sub, n_resamples=200)["algorithms"][algorithm]
        champions = sub.champions()
        champion_T = true_fitness(landscape, T, champions["body_id"])
        change_before = (body["before"] - body["parent"]).to_numpy()
        change_before = change_before[np.isfinite(change_before)] if learning else np.zeros(0)
        out["arms"][name] = {
            "algorithm": algorithm, "learning": learning, "n_runs": int(len(spent)),
            "episodes_per_run": {"mean": float(spent.mean()), "min": int(spent.min()), "max": int(spent.max())},
            "counterfactual_accuracy": cf["mean_accuracy"],
            "counterfactual_accuracy_body": cf["mean_accuracy_body"],
            "run_counterfactual_accuracy_body": cf["run_accuracy_body"],
            "counterfactual_accuracy_body_by_generation": cf["accuracy_body"],
            "replay_check": cf["replay_check"],
            "fitness_change_observed": fc["mean_observed"], "fitness_change_true": fc["mean_true"],
            "fitness_change_before_learning": float(change_before.mean()) if len(change_before) else None,
            "n_body_mutants": int(len(body)),
            "spearman_with_T_before": _spearman(body["T"].to_numpy(), body["before"].to_numpy()),
            "spearman_with_T_after": _spearman(body["T"].to_numpy(), body["after"].to_numpy()),
            "champions": {**fitness_summary(champions["fitness"].to_numpy(np.float64), thr,
                                            champions["body_id"].to_numpy()),
                          "champion_true_fitness": champion_T,
                          "n_reaching_near_optimal_by_true_fitness": int((champion_T >= thr).sum())},
        }
        shown = np.random.default_rng(0).permutation(len(body))[:SHOWN_MUTANTS]
        out["shown_mutants"][name] = body.iloc[np.sort(shown)]
    for name, entry in out["arms"].items():
        plain = out["arms"].get(entry["algorithm"])
        if entry["learning"] and plain:
            entry["vs_plain"] = _against_plain(plain, name, entry)
    return out


def _against_plain(plain: dict, name: str, entry: dict) -> dict:
    """Mann-Whitney U of a learning arm against its algorithm without learning, run by run:
    body-mutant selection accuracy, and the T of the champions' bodies. Beside them, the plain
    arm's accuracy over only the generations the learning arm reached: equal episodes give a
    learning run far fewer generations, and accuracy drifts as a run goes on."""
    def test(key):
        row, = mann_whitney_pairs({entry["algorithm"]: key(plain), name: key(entry)})
        return row
    reached = len(entry["counterfactual_accuracy_body_by_generation"])
    early = np.asarray(plain["counterfactual_accuracy_body_by_generation"][:reached], dtype=float)
    return {"counterfactual_accuracy_body": test(lambda e: e["run_counterfactual_accuracy_body"]),
            "champion_true_fitness": test(lambda e: e["champions"]["champion_true_fitness"]),
            "plain_accuracy_body_same_generations": float(np.nanmean(early)) if np.isfinite(early).any() else None}


def plot_body_mutants(numbers: dict, path) -> Path:
    """Per arm: body mutants' fitness (before learning, grey; as selection saw it, coloured)
    against T of their bodies."""
    plt = figures.pyplot()
    names = list(numbers["arms"])
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names) + 0.6, 3.9), squeeze=False,
                             sharex=True, sharey=True)
    for ax, name in zip(axes[0], names):
        body, entry = numbers["shown_mutants"][name], numbers["arms"][name]
        color = figures.color(entry["algorithm"])
        if entry["learning"]:
            ax.scatter(body["T"], body["before"], s=5, color="0.6", alpha=0.5, edgecolors="none",
                       label=f"before learning (Spearman {_value(entry['spearman_with_T_before'])})")
        ax.scatter(body["T"], body["after"], s=5, color=color, alpha=0.5, edgecolors="none",
                   label=f"{'after learning' if entry['learning'] else 'observed'} "
                         f"(Spearman {_value(entry['spearman_with_T_after'])})")
        if len(body):
            lo, hi = np.nanmin(body["T"]), np.nanmax(body["T"])
            ax.plot([lo, hi], [lo, hi], color="k", lw=0.6)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("T of the body")
        ax.legend(fontsize=7, loc="upper left", markerscale=3)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("fitness selection saw")
    fig.suptitle("Body mutants: observed fitness against the landscape T (a sample of each arm)", fontsize=9)
    fig.tight_layout()
    return figures.save(fig, path)


def _value(v) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def _against_plain_text(entry: dict) -> str:
    tests = entry.get("vs_plain")
    if not tests:
        return ""
    accuracy, champions = tests["counterfactual_accuracy_body"], tests["champion_true_fitness"]
    return (f" (against {entry['algorithm']} without learning, Mann-Whitney over runs: accuracy "
            f"{p_text(accuracy['p_value'])}, champions' T {p_text(champions['p_value'])}; its accuracy over "
            f"the same generations {_value(tests['plain_accuracy_body_same_generations'])})")


def learning(landscape: Landscape, T: np.ndarray, records: CooptRecords, out_dir) -> Result:
    """The ``analyze learning`` Result."""
    if not records.learns:
        raise ValueError("no co-optimization records with --learning among --runs")
    numbers = learning_numbers(landscape, T, records)
    path = plot_body_mutants(numbers, Path(out_dir) / "learning-body-mutants.png")
    parts = "; ".join(
        f"{name}: {e['episodes_per_run']['mean']:,.0f} episodes a run, body-mutant selection accuracy "
        f"{_value(e['counterfactual_accuracy_body'])}, fitness change {_value(e['fitness_change_observed'])} "
        f"observed vs {_value(e['fitness_change_true'])} in T, {e['champions']['n_reaching_near_optimal_by_true_fitness']} "
        f"of {e['n_runs']} champions near-optimal in T{_against_plain_text(e)}"
        for name, e in numbers["arms"].items())
    checks = [e["replay_check"] for e in numbers["arms"].values()]
    replayed = (f" Selection replayed from the pool tables with the recorded fitness: "
                f"{sum(c['reproduced'] for c in checks):,} of {sum(c['generations'] for c in checks):,} "
                f"generations checked reproduce the records.")
    summary = f"Co-optimization with and without lifetime learning, per arm: {parts}.{replayed}"
    shown = numbers.pop("shown_mutants")
    numbers["n_shown_mutants"] = {k: int(len(v)) for k, v in shown.items()}
    return Result("learning", numbers, [path], summary)
