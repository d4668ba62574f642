"""Two landscapes of the same bodies compared: which estimate is higher, and do they rank alike?

Used to compare controller trainers (e.g. the paper's AFPO against PGPE, or two versions of a
trainer) at the same budget: per body the gain ``b - a`` of the second landscape's fitness over
the first's, and the Spearman correlation of the two, over every body and over the best 10%;
or a trainer against the best open-loop gait of each body (a gait screen), which needs none.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import stats

from analysis import figures
from analysis.landscape import Landscape, load, load_screen
from analysis.result import Result
from analysis.stats import top_fraction_rows
from evo.landscape import records

TOP_FRACTION = 0.1
MIN_RANKED = 5  # fewer bodies give no rank correlation worth quoting (two always give +-1)


def _spearman(a: np.ndarray, b: np.ndarray) -> dict:
    if len(a) < MIN_RANKED:
        return {"n": int(len(a)), "rho": None, "p_value": None}
    rho, p = stats.spearmanr(a, b)
    return {"n": int(len(a)), "rho": float(rho), "p_value": float(p)}


def _rho(numbers: dict, key: str) -> str:
    rho = numbers[key]["rho"]
    return "n/a" if rho is None else f"{rho:.3f}"


def compare_numbers(ids, a: np.ndarray, b: np.ndarray, top_fraction: float = TOP_FRACTION) -> dict:
    """Gain of b over a per body and the rank agreement of a and b.

    Args:
        ids: int (n,) the bodies, in the order of a and b.
        a, b: float (n,) the two landscapes' fitness (finite).
        top_fraction: the share of best bodies for the top rank correlations.

    Returns:
        n_bodies, median/mean gain (b - a), share of bodies with b > a (improved) and b < a,
        the largest gains either way, spearman over all bodies, over the top fraction by a
        and by b, and over their union; medians and bests of both.
    """
    ids, a, b = np.asarray(ids), np.asarray(a, np.float64), np.asarray(b, np.float64)
    gain = b - a
    top_a, top_b = top_fraction_rows(a, top_fraction), top_fraction_rows(b, top_fraction)
    union = np.union1d(top_a, top_b)
    return {
        "n_bodies": int(len(ids)), "top_fraction": top_fraction,
        "median_gain": float(np.median(gain)), "mean_gain": float(gain.mean()),
        "share_improved": float(np.mean(gain > 0)), "share_worse": float(np.mean(gain < 0)),
        "max_gain": float(gain.max()), "min_gain": float(gain.min()),
        "wilcoxon_p_value": float(stats.wilcoxon(gain).pvalue) if np.any(gain) else None,
        "spearman_all": _spearman(a, b), "spearman_top_by_a": _spearman(a[top_a], b[top_a]),
        "spearman_top_by_b": _spearman(a[top_b], b[top_b]),
        "spearman_top_union": _spearman(a[union], b[union]),
        "n_top_shared": int(len(np.intersect1d(top_a, top_b))), "n_top": int(len(top_a)),
        "a": {"median": float(np.median(a)), "best": float(a.max()), "best_id": int(ids[a.argmax()])},
        "b": {"median": float(np.median(b)), "best": float(b.max()), "best_id": int(ids[b.argmax()])},
    }


def plot_comparison(a, b, numbers: dict, labels: tuple[str, str], path) -> Path:
    """Scatter of b against a (the diagonal: equal estimates; the top fraction marked), and
    the histogram of the gains."""
    plt = figures.pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4.4))
    top = np.zeros(len(a), bool)
    top[top_fraction_rows(a, numbers["top_fraction"])] = True
    top[top_fraction_rows(b, numbers["top_fraction"])] = True
    left.scatter(a[~top], b[~top], s=10, color="0.45", label="bodies")
    left.scatter(a[top], b[top], s=16, color="#D55E00",
                 label=f"top {numbers['top_fraction']:.0%} of either")
    lo, hi = min(a.min(), b.min()), max(a.max(), b.max())
    left.plot([lo, hi], [lo, hi], color="k", lw=0.8, ls="--")
    left.set_xlabel(f"{labels[0]}: {figures.FITNESS}")
    left.set_ylabel(f"{labels[1]}")
    left.set_title(f"Spearman {_rho(numbers, 'spearman_all')} (all), "
                   f"{_rho(numbers, 'spearman_top_union')} (top)", fontsize=10)
    left.legend(fontsize=8, loc="best")
    gain = b - a
    right.hist(gain, bins=40, color="#0072B2")
    right.axvline(0, color="k", lw=0.8)
    right.axvline(numbers["median_gain"], color="#D55E00", lw=1.2,
                  label=f"median {numbers['median_gain']:+.3f}")
    right.set_xlabel(f"gain: {labels[1]} - {labels[0]}")
    right.set_ylabel("bodies")
    right.set_title(f"{numbers['share_improved']:.0%} of {numbers['n_bodies']} bodies improved",
                    fontsize=10)
    right.legend(fontsize=8)
    fig.tight_layout()
    return figures.save(fig, path)


def _load_pair(path_a, path_b, screen_column: str) -> tuple[Landscape, Landscape]:
    """The two sides: landscape directories, or one of them a gait screen's CSV, read in the
    other's grid and task."""
    is_screen = [Path(p).is_file() for p in (path_a, path_b)]
    if all(is_screen):
        raise ValueError(f"{path_a} and {path_b} are both files: compare a gait screen with a "
                         "landscape directory")
    if not any(is_screen) and screen_column != "fitness":
        raise ValueError("--robust reads a gait screen's robust_fitness; neither side is a screen")
    if is_screen[0]:
        b = load(path_b)
        return load_screen(path_a, b.grid, b.task["name"], screen_column), b
    a = load(path_a)
    return a, (load_screen(path_b, a.grid, a.task["name"], screen_column) if is_screen[1]
               else load(path_b))


def _values(land: Landscape, updated: bool) -> tuple[np.ndarray, str]:
    """What a side compares: T where asked (a gait screen has none: its own values), else the
    fitness as swept; and the name of that column."""
    if land.manifest.get("kind") == "screen":
        return land.initial, f"screen {land.manifest['column']}"
    if not updated:
        return land.initial, "best_fitness"
    if not land.is_updated:
        raise ValueError(f"{land.directory}: no updated fitness (T) to compare; give the "
                         "`landscape update` directory, or leave out --updated")
    return land.updated, records.UPDATED


def compare_landscapes(dir_a, dir_b, out_dir, labels: tuple[str, str] | None = None,
                       name: str = "compare", common: bool = False, updated: bool = False,
                       robust: bool = False) -> Result:
    """Compares two landscape directories of the same bodies; writes NAME.json and NAME.png.

    Either side may be a gait screen's CSV instead (`cli.py screen --out`): its rows of the
    other side's task, each body's best open-loop gait, say what no training reaches.

    ``common`` compares the bodies both hold instead (e.g. a replicate sweep of a selection
    against the whole landscape); the JSON then says so (``"bodies": "common"``).
    ``updated`` compares T, each body's best known fitness, of updated landscapes (``landscape
    update``) instead of their fitness as swept; ``robust`` a gait screen's median under
    perturbations instead of its screened value. The JSON's ``"fitness"`` names each side's.

    Raises:
        ValueError: if the two hold different bodies (without ``common``) or grids, fewer than
            three common bodies, or non-finite fitness.
    """
    a, b = _load_pair(dir_a, dir_b, "robust_fitness" if robust else "fitness")
    labels = labels or (Path(dir_a).name, Path(dir_b).name)
    ids = np.intersect1d(a.ids, b.ids) if common else a.ids
    if a.grid != b.grid or (not common and not np.array_equal(a.ids, b.ids)) or len(ids) < 3:
        raise ValueError(f"{dir_a} and {dir_b} hold different bodies ({len(a.ids):,} {a.grid} "
                         f"against {len(b.ids):,} {b.grid}, {len(ids):,} in common); compare "
                         "landscapes of one selection" + ("" if common else ", or pass --common"))
    (values_a, column_a), (values_b, column_b) = _values(a, updated), _values(b, updated)
    fitness_a, fitness_b = values_a[a.index_of(ids)], values_b[b.index_of(ids)]
    for path, fitness, column in ((dir_a, fitness_a, column_a), (dir_b, fitness_b, column_b)):
        if not np.isfinite(fitness).all():
            raise ValueError(f"{path}: non-finite {column}; cannot rank it")
    numbers = {"labels": list(labels), "bodies": "common" if common else "all",
               "fitness": [column_a, column_b],
               **compare_numbers(ids, fitness_a, fitness_b)}
    figure = plot_comparison(fitness_a, fitness_b, numbers, labels, Path(out_dir) / f"{name}.png")
    summary = (f"{labels[1]} against {labels[0]} on {numbers['n_bodies']} bodies: median gain "
               f"{numbers['median_gain']:+.3f}, {numbers['share_improved']:.0%} improved; Spearman "
               f"{_rho(numbers, 'spearman_all')} over all {'common ' if common else ''}bodies, "
               f"{_rho(numbers, 'spearman_top_union')} over the top "
               f"{numbers['top_fraction']:.0%} of either")
    result = Result(name, numbers, [figure], summary)
    result.write_json(out_dir)
    return result
