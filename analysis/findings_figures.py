"""The findings of several studies side by side: one figure per analysis, one panel per study.

Reads the same `analyze all` output folders as `analysis.findings` (its table gives the numbers,
these figures the shapes behind them), so a study on another task is compared with the paper's
by one command: ``analyze findings --study LABEL=DIR ... --figures OUT``. Each panel has its own
fitness axis: the tasks' rewards are on different scales. A study lacking an analysis gets a
panel that says so.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from analysis import coopt_figures, figures
from analysis.landscape_stats import subset_label
from evo.coopt.algorithms import CO_OPTIMIZERS


def _ranking(ax, n: dict) -> None:
    for key, values in n["spearman"].items():
        if values is not None:
            ax.plot(np.arange(1, len(values) + 1), values, label=subset_label(key))
    ax.axhline(0.9, ls=":", color="0.5")
    ax.set(xlabel="trainer generation", ylabel="Spearman ρ with the final ranking")
    ax.legend(fontsize=7)


def _distribution(ax, n: dict) -> None:
    ax.stairs(n["histogram"]["counts"], n["histogram"]["edges"], fill=True, color="0.6")
    ax.axvline(n.get("nonfunctional_below", -4.4), ls=":", color="r", label="non-functional below")
    ax.set(xlabel="fitness (as swept)", ylabel="bodies")
    ax.legend(fontsize=7)


def _ruggedness(ax, n: dict) -> None:
    near = n["mean_distance_to_near_optimal_local_max"]
    values = [n["mean_distance_to_nearest_local_max"], n["mean_distance_to_global_max"],
              np.nan if near is None else near]
    ax.bar(["nearest\nlocal max", "global max", "near-optimal\nlocal max"], values, color="0.5")
    ax.set(ylabel="mean distance (body edits)",
           xlabel=f"{n['n_local_maxima']} local maxima of {n['n_bodies']:,} bodies")


def _per_algorithm_bars(ax, values: dict, ylabel: str, order=CO_OPTIMIZERS) -> None:
    """One bar per algorithm (or group) of `values`, in `order`, in its colour."""
    names = [a for a in order if a in values]
    ax.bar([figures.label(a) for a in names], [values[a] for a in names],
           color=[figures.color(a) for a in names])
    ax.set(ylabel=ylabel)


def _update(ax, n: dict) -> None:
    _per_algorithm_bars(ax, n["n_updated_by_algorithm"], "bodies raised")
    ax.set(xlabel=f"{n['n_updated']:,} of {n['n_bodies']:,} bodies raised")


def _champion_groups(ax, n: dict, names) -> None:
    groups = {a: np.asarray(n["algorithms"][a]["champion_fitness"]) for a in names if a in n["algorithms"]}
    figures.distributions(ax, groups, colors={a: figures.color(a) for a in groups},
                          labels={a: figures.label(a) for a in groups})
    ax.axhline(n["near_optimal_threshold"], ls=":", color="g", label="near-optimal on T")
    ax.set(ylabel="run champion fitness")
    ax.legend(fontsize=7)


def _champions(ax, n: dict) -> None:
    _champion_groups(ax, n, CO_OPTIMIZERS)


def _morph_only(ax, n: dict) -> None:
    _champion_groups(ax, n, [*CO_OPTIMIZERS, "morph-only"])


def _fitness_change(ax, n: dict) -> None:
    names = [a for a in CO_OPTIMIZERS if a in n["algorithms"]]
    x = np.arange(len(names))
    for offset, key, shade in ((-0.2, "mean_observed", "observed"), (0.2, "mean_true", "landscape")):
        ax.bar(x + offset, [n["algorithms"][a][key] for a in names], width=0.4, label=shade,
               color="0.35" if key == "mean_observed" else "0.75")
    ax.set_xticks(x, [figures.label(a) for a in names])
    ax.axhline(0, color="k", lw=0.5)
    ax.set(ylabel="mean fitness change of body mutants")
    ax.legend(fontsize=7)


def _counterfactual(ax, n: dict) -> None:
    window = coopt_figures.counterfactual_window(n)
    coopt_figures.counterfactual_curves(ax, n, "accuracy", window)
    ax.axhline(0.5, ls=":", color="0.5")
    ax.set(xlabel="generation", ylabel=f"selection accuracy\n({window}-generation moving average)")
    ax.legend(fontsize=7)


def _coop_vs_control(ax, n: dict) -> None:
    for b in n["bodies"]:
        values = b.get("control_only_fitness") or []
        ax.scatter(np.full(len(values), b["rank"]), values, s=14, color="0.4",
                   label="control-only runs" if b is n["bodies"][0] else None)
        if b.get("coop_best") is not None:
            ax.scatter([b["rank"]], [b["coop_best"]], marker="_", s=300, color="r",
                       label="co-optimization's best" if b is n["bodies"][0] else None)
    ax.set(xlabel="rank on T", ylabel="fitness")
    ax.legend(fontsize=7)


def _robustness(ax, n: dict) -> None:
    _per_algorithm_bars(ax, {g: entry["mean_upward_bias"] for g, entry in n["groups"].items()},
                        "mean upward bias of stored fitness", order=(*CO_OPTIMIZERS, "control-only"))


# (analysis file, figure title, panel)
PANELS: list[tuple[str, str, Callable]] = [
    ("ranking", "Ranking convergence while training the landscape", _ranking),
    ("distribution", "Fitness distribution of the landscape", _distribution),
    ("ruggedness", "Ruggedness: distance to local and global maxima", _ruggedness),
    ("landscape-update", "Bodies raised by co-optimization", _update),
    ("champions", "Run champions of the co-optimizers", _champions),
    ("morph-only", "Morphology-only evolution against co-optimization", _morph_only),
    ("fitness-change", "Fitness change of body mutants, observed against the landscape", _fitness_change),
    ("counterfactual", "Counterfactual selection accuracy", _counterfactual),
    ("coop-vs-control", "Co-optimization against control-only on T's best bodies", _coop_vs_control),
    ("robustness", "Upward bias of stored champion fitness", _robustness),
]


def plot_findings(studies: dict[str, Path], out_dir) -> list[Path]:
    """One PNG per analysis in `out_dir`, one panel per study (column label -> `analyze all`
    output directory); returns the paths written."""
    plt = figures.pyplot()
    written = []
    for name, title, draw in PANELS:
        fig, axes = plt.subplots(1, len(studies), figsize=(4.2 * len(studies), 3.6), squeeze=False)
        for ax, (study, directory) in zip(axes[0], studies.items()):
            ax.set_title(study, fontsize=10)
            path = Path(directory) / f"{name}.json"
            if not path.exists():
                ax.text(0.5, 0.5, f"no {name} analysis", ha="center", va="center", transform=ax.transAxes)
                ax.set_axis_off()
                continue
            try:
                draw(ax, json.loads(path.read_text()))
            except (KeyError, TypeError) as e:
                plt.close(fig)
                raise ValueError(f"{path}: not an `analyze {name}` output ({e!r} missing)") from None
        fig.suptitle(title)
        fig.tight_layout()
        written.append(figures.save(fig, Path(out_dir) / f"{name}.png"))
    return written
