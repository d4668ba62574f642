"""Matplotlib helpers shared by the analyses' figures: algorithm names and colours, saving,
distributions with significance bars, and bodies drawn in the project's material colours."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.stats import significance_stars
from evo.coopt.algorithms import ALGORITHMS
from voxtaichi.tasks.base import CONTROL_PENALTY

# one name and one colour per algorithm in every figure, from its spec
LABELS = {name: spec.label for name, spec in ALGORITHMS.items()}
COLORS = {name: spec.color for name, spec in ALGORITHMS.items()}
# every task: its horizon sets what standing still scores (-5 on Walker-v0, -10 over 1,000 env
# steps), which the distribution figure marks (analysis.stats.walks_from)
FITNESS = f"fitness (episode reward - {CONTROL_PENALTY:g} per control step)"


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def label(algorithm: str) -> str:
    return LABELS.get(algorithm, algorithm)


def color(algorithm: str) -> str:
    """An algorithm's colour (grey for a name no spec has, e.g. a learning arm's)."""
    return COLORS.get(algorithm, "0.4")


def save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path


def distributions(ax, groups: dict[str, np.ndarray], colors=None, labels=None, rng_seed: int = 0,
                  widths: float = 0.6, mark: str = "mean", violin_color: str | None = None,
                  max_points: int | None = None, max_kde: int | None = None, dot_size: float = 14) -> None:
    """Violins, box plots and jittered points of several groups, one marker per group.

    Args:
        ax: the axes.
        groups: {key: values}; positions 0, 1, ... in the dict's order; empty groups leave a gap.
        colors: {key: colour} of the points.
        labels: {key: tick label}.
        mark: "mean" (red cross) or "max" (orange bar: the best of the group).
        violin_color: fill of the violins; None draws outlines.
        max_points: draw at most this many points per group (a random sample).
        max_kde: estimate each violin's density from at most this many values.
        dot_size: marker area of the points.
    """
    rng = np.random.default_rng(rng_seed)
    keys = list(groups)
    for i, key in enumerate(keys):
        y = np.asarray(groups[key], float)
        y = y[np.isfinite(y)]
        if not len(y):
            continue
        if len(y) > 1 and np.ptp(y) > 0:
            kde = y if max_kde is None or len(y) <= max_kde else rng.choice(y, max_kde, replace=False)
            body = ax.violinplot([kde], positions=[i], widths=widths, showextrema=False)["bodies"][0]
            body.set_facecolor(violin_color or "none")
            body.set_edgecolor("none" if violin_color else "#282724")
            body.set_alpha(0.35 if violin_color else 1.0)
        ax.boxplot([y], positions=[i], widths=widths * 0.35, showfliers=False, showcaps=False,
                   medianprops=dict(color="#333333", lw=2.2), boxprops=dict(color="#666666"),
                   whiskerprops=dict(color="#666666"))
        dots = y if max_points is None or len(y) <= max_points else rng.choice(y, max_points, replace=False)
        color = (colors or {}).get(key, "#2a475e")
        ax.scatter(i + rng.normal(0, widths / 10, len(dots)), dots, s=dot_size, color=color,
                   alpha=0.7 if max_points is None else 0.35, zorder=3, edgecolors="none")
        if mark == "mean":
            ax.scatter([i], [y.mean()], marker="x", s=70, color="#850e00", zorder=4, linewidths=2)
        else:
            ax.scatter([i], [y.max()], marker="_", s=80, color="#D55E00", zorder=4)
    ax.set_xticks(range(len(keys)))
    ax.set_xticklabels([(labels or {}).get(k, k) for k in keys])
    ax.set_xlim(-0.6, len(keys) - 0.4)


def significance_bars(ax, tests: list[dict], keys: list[str]) -> None:
    """Brackets with stars over the pairs of ``tests`` (``mann_whitney_pairs`` rows) that are
    significant (p < 0.05), stacked above the data."""
    lo, hi = ax.get_ylim()
    step, level = 0.07 * (hi - lo), 0
    for test in tests:
        stars = significance_stars(test["p_value"])
        if not stars or test["a"] not in keys or test["b"] not in keys:
            continue
        i, j = sorted((keys.index(test["a"]), keys.index(test["b"])))
        y = hi + step * (level + 0.3)
        ax.plot([i, i, j, j], [y - step * 0.25, y, y, y - step * 0.25], color="k", lw=1.2)
        ax.text((i + j) / 2, y, stars, ha="center", va="bottom")
        level += 1
    if level:
        ax.set_ylim(lo, hi + step * (level + 0.6))


def body_image(bodies, labels=None, n_cols=None, cell_px: int = 14) -> np.ndarray:
    """RGB image of bodies (``voxtaichi.render.draw_bodies``: the project's material colours)."""
    from voxtaichi.render import draw_bodies
    return draw_bodies(list(bodies), n_cols=n_cols, cell_px=cell_px, labels=labels)


def bodies_under_ticks(ax, bodies, positions, labels=None, zoom: float = 1.0, y: float = -0.02,
                       cell_px: int = 12) -> None:
    """Draws one body (with an optional label under it) below each x position of ``ax``; leave
    room with ``fig.subplots_adjust(bottom=...)``."""
    from matplotlib.offsetbox import AnnotationBbox, OffsetImage
    labels = [None] * len(bodies) if labels is None else labels
    for body, x, text in zip(bodies, positions, labels):
        box = OffsetImage(body_image([body], None if text is None else [text], cell_px=cell_px), zoom=zoom)
        ab = AnnotationBbox(box, (x, y), xycoords=("data", "axes fraction"), box_alignment=(0.5, 1.0),
                            frameon=False, annotation_clip=False)
        ax.add_artist(ab)


def material_legend(fig, y: float = 0.0) -> None:
    """A one-row legend of the four voxel materials in their drawing colours, at the bottom."""
    from matplotlib.patches import Patch
    from voxtaichi.morphology import H_ACT, RIGID, SOFT, V_ACT
    from voxtaichi.render import COLORS as MATERIAL_COLORS
    names = {RIGID: "rigid", SOFT: "soft", H_ACT: "horizontal actuator", V_ACT: "vertical actuator"}
    handles = [Patch(facecolor=np.asarray(MATERIAL_COLORS[m]) / 255, edgecolor="0.35", label=n)
               for m, n in names.items()]
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, y), ncol=4, fontsize=7,
               frameon=False, title="voxels", title_fontsize=7)
