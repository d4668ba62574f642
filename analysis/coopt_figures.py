"""The figures of the co-optimization analyses (matplotlib), drawn from their numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis import figures
from analysis.coopt_numbers import smoothing_window
from analysis.coopt_text import p_label
from analysis.landscape import Landscape, Update
from analysis.stats import MIN_CONTROL_RUNS, moving_average
from voxtaichi.morphology import bodies_from_ids


def violins(groups: dict, tests: list[dict], thr: float, title: str, path, ylabel=figures.FITNESS) -> Path:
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


def plot_champion_local_maxima(numbers: dict, path) -> Path:
    plt = figures.pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    algos = list(numbers["algorithms"])
    for k, algorithm in enumerate(algos):
        s = numbers["algorithms"][algorithm]
        offset = (k - (len(algos) - 1) / 2) * 0.12
        ax.scatter(s["champion_fitness"], np.asarray(s["uphill_steps_to_local_max"]) + offset, s=24, alpha=0.55,
                   color=figures.color(algorithm),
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


def plot_fitness_change(numbers: dict, path) -> Path:
    plt = figures.pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.6))
    for algorithm, entry in numbers["algorithms"].items():
        x = np.arange(1, entry["n_generations"] + 1)
        color = figures.color(algorithm)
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


def counterfactual_window(numbers: dict) -> int:
    """The moving-average window of a counterfactual analysis's accuracy curves."""
    return smoothing_window(max(e["n_generations"] for e in numbers["algorithms"].values()))


def counterfactual_curves(ax, numbers: dict, key: str, window: int) -> None:
    """Each algorithm's accuracy per generation (`key`: "accuracy" or "accuracy_body"), as a
    `window`-generation moving average, its mean in the legend."""
    for algorithm, entry in numbers["algorithms"].items():
        curve = np.asarray(entry[key], float)
        x = np.arange(1, len(curve) + 1)
        mean = entry[f"mean_{key}"]
        ax.plot(x, moving_average(curve, window), color=figures.color(algorithm),
                label=f"{figures.label(algorithm)} (mean {mean:.2f})" if mean is not None else figures.label(algorithm))


def plot_counterfactual(numbers: dict, path, window: int | None = None) -> Path:
    if window is None:
        window = counterfactual_window(numbers)
    plt = figures.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, key, title in ((axes[0], "accuracy", "all new offspring (body and brain mutants)"),
                           (axes[1], "accuracy_body", "body-mutation offspring")):
        counterfactual_curves(ax, numbers, key, window)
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


def plot_coop_vs_control(numbers: dict, grid: str, path) -> Path:
    plt = figures.pyplot()
    bodies = numbers["bodies"]
    fig, ax = plt.subplots(figsize=(1.7 * len(bodies) + 2.5, 5.0))
    x = np.arange(len(bodies))
    rng = np.random.default_rng(0)
    for i, b in enumerate(bodies):
        c = np.asarray(b["control_only_fitness"], float)
        ax.scatter(i + rng.normal(0, 0.05, len(c)), c, s=26, color=figures.color("control-only"), zorder=3,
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
    top.set_xticklabels([f"P {p_label(b['p_control_reaches'])}; {b['control_reaching']['n_reaching']} of "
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
            ax.plot(ctrl["generation"], ctrl["fitness"], color=figures.color("control-only"), alpha=0.8, lw=1,
                    label="control-only run champions' lineages" if k == 0 else None)
        line = item["coop"]
        color = figures.color(item["coop_algorithm"])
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
