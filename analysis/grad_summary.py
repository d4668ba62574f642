"""Gradient training against evolution: the figure of one `grad compare` report, and one table
and one figure across methods and budgets.

Inputs are the artefacts the command line writes: `grad compare` reports (compare.json, one
per gradient setting, all against the same AFPO run), optionally a sweep of the same bodies
at a larger AFPO budget (a landscape directory, e.g. the paper's 300 generations) and a gait
screen (`python cli.py screen --out`), the untrained baseline. Everything is keyed by
morphology id, so a body missing from an input is an error, never a silent gap.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from evo.landscape.records import TRAJECTORY, load_landscape, read_manifest
from voxtaichi.gaits import gait_family
from voxtaichi.morphology import format_body
from voxtaichi.tasks.walker import MAX_ENV_STEPS


def method_label(config: dict) -> str:
    """A short name for a `grad compare` report's gradient setting."""
    grad = config["grad"]
    name = "gradient, open loop" if grad["open_loop"] else "gradient, MLP"
    if grad["truncate"]:
        name += f", truncated {grad['truncate']}"
    return f"{name} (lr {grad['lr']:g})"


def load_compare(path) -> dict:
    """A `grad compare` report from its directory or its compare.json."""
    path = Path(path)
    path = path / "compare.json" if path.is_dir() else path
    try:
        report = json.loads(path.read_text())
        report["bodies"][0]["afpo"]["env_steps"]
    except (OSError, ValueError, KeyError, IndexError, TypeError) as err:
        raise ValueError(f"{path} is not a `grad compare` report: {err}") from None
    return report


def afpo_curves(directory, ids) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Best-so-far fitness against env steps (<=: episodes that end early count 500) of a sweep.

    Returns:
        {morphology id: (env steps after each generation, best fitness)} for `ids`.

    Raises:
        ValueError: if the directory is not a finished sweep or lacks one of the ids.
    """
    manifest = read_manifest(directory)
    if manifest is None:
        raise ValueError(f"{directory} holds no sweep (no manifest)")
    config = manifest.get("config") or {}
    if manifest.get("kind") != "sweep" or "pop_size" not in config:
        raise ValueError(f"{directory} is not a sweep made by `python cli.py sweep` (its budget is unknown)")
    frame = load_landscape(directory, columns=["morphology_id", TRAJECTORY]).set_index("morphology_id")
    missing = sorted(set(int(i) for i in ids) - set(frame.index))
    if missing:
        raise ValueError(f"sweep {directory} has no result for morphology ids {missing}")
    pop, newcomers = config["pop_size"], config["n_newcomers"]
    curves = {}
    for i in ids:
        best = np.asarray(frame.loc[int(i), TRAJECTORY], np.float64)
        generations = np.arange(len(best))  # 0: the initial population
        curves[int(i)] = ((pop + generations * (pop + newcomers)) * MAX_ENV_STEPS, best)
    return curves


def _screened(screen: pd.DataFrame, body_id: int) -> float:
    """A body's best travelling-wave fitness from a `python cli.py screen` table."""
    hit = screen.loc[screen.morphology_id == body_id, "fitness"]
    if hit.empty:
        raise ValueError(f"the gait screen has no result for morphology id {body_id}")
    return float(hit.iloc[0])


def summary_table(reports: list[dict], long_afpo: dict | None = None, long_label: str = "",
                  screen: pd.DataFrame | None = None) -> pd.DataFrame:
    """Final fitness of every method per body, with the env steps it simulated.

    The gradient's fitness is its best controller re-evaluated by the evaluator AFPO uses
    (`grad_best_reevaluated`), so both columns mean the same thing.
    """
    rows = []
    first = reports[0]
    ids = [row["morphology_id"] for row in first["bodies"]]
    for report in reports:
        if [row["morphology_id"] for row in report["bodies"]] != ids:
            raise ValueError("the grad compare reports are of different bodies")
    for m, body_id in enumerate(ids):
        base = first["bodies"][m]
        body = format_body(base["body"])
        rows.append(dict(morphology_id=body_id, body=body, method="AFPO (same budget)",
                         env_steps=base["afpo"]["env_steps"][-1], fitness=base["afpo_best"]))
        for report in reports:
            row = report["bodies"][m]
            rows.append(dict(morphology_id=body_id, body=body, method=method_label(report["config"]),
                             env_steps=row["grad"]["env_steps"][-1], fitness=row["grad_best_reevaluated"]))
        if long_afpo is not None:
            steps, best = long_afpo[body_id]
            rows.append(dict(morphology_id=body_id, body=body, method=long_label,
                             env_steps=int(steps[-1]), fitness=float(best[-1])))
        if screen is not None:
            rows.append(dict(morphology_id=body_id, body=body, method="best travelling wave (no training)",
                             env_steps=len(gait_family()) * MAX_ENV_STEPS, fitness=_screened(screen, body_id)))
    return pd.DataFrame(rows)


def _body_panels(rows: list[dict], panel_size=(4.4, 3.3)):
    """A figure with one labelled panel per body row of a report: (figure, axes in row order)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_cols = min(3, len(rows))
    n_rows = -(-len(rows) // n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(panel_size[0] * n_cols, panel_size[1] * n_rows),
                             squeeze=False)
    for ax, row in zip(axes.flat, rows):
        ax.set_title(f"id {row['morphology_id']}  {format_body(row['body'])}", fontsize=9)
        ax.set_xlabel("simulated env steps")
        ax.set_ylabel("best fitness")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(rows):]:
        ax.axis("off")
    return fig, list(axes.flat)[:len(rows)]


def _save(fig, path) -> None:
    import matplotlib.pyplot as plt
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_compare(report: dict, path) -> None:
    """One `grad compare` report: best-so-far fitness of both methods against simulated env
    steps, and each gradient training episode's fitness (dots), one panel per body (PNG)."""
    fig, axes = _body_panels(report["bodies"], (4.2, 3.2))
    for ax, row in zip(axes, report["bodies"]):
        for name, label in (("afpo", "AFPO (evolution)"), ("grad", "gradient (Adam)")):
            ax.step(row[name]["env_steps"], row[name]["best_fitness"], where="post", label=label)
        if "fitness" in row["grad"]:
            ax.plot(row["grad"]["env_steps"], row["grad"]["fitness"], ".", ms=2, alpha=0.4, color="C1")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def plot_budget_curves(reports: list[dict], path, long_afpo: dict | None = None, long_label: str = "",
                       screen: pd.DataFrame | None = None) -> None:
    """Best-so-far fitness against simulated env steps (log scale) of several reports, a longer
    AFPO run and the gait screen, one panel per body (PNG)."""
    bodies = reports[0]["bodies"]
    fig, axes = _body_panels(bodies)
    for m, (ax, base) in enumerate(zip(axes, bodies)):
        body_id = base["morphology_id"]
        if long_afpo is not None:
            steps, best = long_afpo[body_id]
            ax.step(steps, best, where="post", color="C0", alpha=0.45, label=long_label)
        ax.step(base["afpo"]["env_steps"], base["afpo"]["best_fitness"], where="post", color="C0",
                label="AFPO (same budget)")
        for k, report in enumerate(reports):
            row = report["bodies"][m]
            ax.step(row["grad"]["env_steps"], row["grad"]["best_fitness"], where="post", color=f"C{k + 1}",
                    label=method_label(report["config"]))
        if screen is not None:
            ax.axhline(_screened(screen, body_id), color="k", ls="--", lw=1, label="best travelling wave")
        ax.set_xscale("log")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 3), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.07 + 0.02 * (len(labels) > 3), 1, 1))
    _save(fig, path)
