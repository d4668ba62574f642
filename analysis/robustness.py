"""Which stored fitness values survive round-off: champions and T's best bodies re-evaluated
under tiny perturbations of their controllers.

A closed-loop episode is chaotic at round-off: a controller whose weights move by one part in
1e12 can walk a different distance. Every stored best fitness is a maximum over thousands of
such draws, so it is biased upward, and two bodies 1e-4 apart are ordered by luck. This
analysis re-evaluates each run champion (co-optimizers and control-only) and the controller
behind each of T's best bodies, unperturbed and under ``N_PERTURBATIONS`` multiplicative
perturbations ``w * (1 + RELATIVE_PERTURBATION * N(0, 1))`` (weights that are 0, outside the
body's own network, stay 0), and reports each one's robust value (the median), its spread,
the upward bias of the stored values, and the findings computed both ways.

Unlike the other analyses it runs the simulator (``voxtaichi.evaluate_mlp``, f64, CPU): about
17 episodes per individual, seconds for the 2x2 study.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from analysis import figures
from analysis.landscape import COOPTIMIZERS, Landscape, top_positions
from analysis.landscape_stats import NEAR_OPTIMAL, threshold
from analysis.stats import walks_from
from analysis.result import Result
from voxtaichi import perturbation
from voxtaichi.perturbation import perturbed

RELATIVE_PERTURBATION = perturbation.RELATIVE
N_PERTURBATIONS = perturbation.COUNT
TOP_BODIES = 5
GROUPS = (*COOPTIMIZERS, "control-only")


def perturbed_fitness(body_ids, grid: str, weights: np.ndarray, n: int = N_PERTURBATIONS,
                      scale: float = RELATIVE_PERTURBATION, seed: int = 0,
                      task: str = "Walker-v0") -> np.ndarray:
    """float64 (M, n + 1): column 0 each controller re-evaluated as stored, then n perturbed.

    Each controller's perturbations are `voxtaichi.perturbation.perturbed`'s, so its values do
    not depend on which others are evaluated beside it. All M * (n + 1) episodes go to the
    simulator in one batch.
    """
    import voxtaichi
    from voxtaichi.morphology import bodies_from_ids

    weights = np.asarray(weights, np.float64)
    m, w = weights.shape
    batch = np.repeat(weights[:, None, :], n + 1, axis=1)
    for i in range(m):
        batch[i, 1:] = perturbed(weights[i], n, scale, seed)
    bodies = bodies_from_ids(np.repeat(np.asarray(body_ids, np.int64), n + 1), grid)
    fitness = voxtaichi.evaluate_mlp(bodies, batch.reshape(m * (n + 1), w), task=task)["fitness"]
    return np.asarray(fitness, np.float64).reshape(m, n + 1)


def _champions(run_dirs) -> pd.DataFrame:
    """Every run champion of the co-optimizers and control-only, with its controller."""
    from evo.coopt.records import load_champions, read_coopt_manifest

    frames = []
    for source, directory in enumerate(run_dirs):
        if read_coopt_manifest(directory)["algorithm"] in GROUPS:
            frames.append(load_champions(directory).assign(source=source))
    if not frames:
        raise ValueError("no afpo, map-elites, mip or control-only records among --runs")
    champions = pd.concat(frames, ignore_index=True)
    if not all(len(w) for w in champions["weights"]):
        raise ValueError("the champions tables hold no controllers to re-evaluate")
    return champions


def _top_controllers(landscape: Landscape, T: np.ndarray, champions: pd.DataFrame) -> list[dict]:
    """T's best bodies, each with the controller that scored its T value where one is stored:
    the sweep's (when T is the swept value) or a run champion's of that body and fitness."""
    from evo.landscape import records

    order = top_positions(landscape, T, TOP_BODIES)
    swept = {}
    if landscape.directory is not None:
        for pos in order:                       # reads only the chunk holding each body
            body = int(landscape.ids[pos])
            try:
                swept[body] = records.read_controller(landscape.directory, body)[1]
            except records.LandscapeFileError:  # no controllers stored (an import, an update)
                pass
    out = []
    for rank, pos in enumerate(order, 1):
        body, value = int(landscape.ids[pos]), float(T[pos])
        item = {"rank": rank, "body_id": body, "T": value, "source": None, "weights": None}
        match = champions[(champions["body_id"] == body) & (champions["fitness"] == value)]
        if value == float(landscape.initial[pos]) and body in swept:
            item.update(source="landscape sweep", weights=swept[body])
        elif len(match):
            row = match.iloc[0]
            item.update(source=f"{row['algorithm']} run {int(row['run'])}", weights=row["weights"])
        out.append(item)
    return out


def mark_ties(bodies: list[dict]) -> list[dict]:
    """Flag each body whose perturbation range overlaps that of the body ranked next. A rank
    without a stored controller (its T came from a co-optimizer's individual that is no run
    champion) breaks the chain: bodies on either side of it are not adjacent."""
    for a, b in zip(bodies, bodies[1:]):
        a["ties_next_within_noise"] = b["rank"] == a["rank"] + 1 and _overlap(a, b)
    return bodies


def _overlap(a: dict, b: dict) -> bool:
    """Whether two individuals' perturbation ranges overlap: their order is within the noise."""
    return bool(a["low"] <= b["high"] and b["low"] <= a["high"])


def _spread(values: np.ndarray) -> dict:
    perturbed = values[1:]
    return {"reevaluated": float(values[0]), "median": float(np.median(perturbed)),
            "low": float(perturbed.min()), "high": float(perturbed.max())}


def robustness_numbers(landscape: Landscape, T: np.ndarray, run_dirs, n: int = N_PERTURBATIONS,
                       scale: float = RELATIVE_PERTURBATION) -> dict:
    """Stored against robust values of every run champion and of T's best bodies."""
    champions = _champions(run_dirs)
    top = [t for t in _top_controllers(landscape, T, champions) if t["weights"] is not None]
    weights = np.stack([*champions["weights"], *(t["weights"] for t in top)])
    body_ids = np.r_[champions["body_id"].to_numpy(np.int64), [t["body_id"] for t in top]].astype(np.int64)
    values = perturbed_fitness(body_ids, landscape.grid, weights, n, scale,
                               task=landscape.task["name"])
    thr, walking = threshold(T, NEAR_OPTIMAL), walks_from(landscape.task)
    individuals = [{"group": str(row["algorithm"]), "source": int(row["source"]), "run": int(row["run"]),
                    "body_id": int(row["body_id"]), "stored": float(row["fitness"]), **_spread(v)}
                   for (_, row), v in zip(champions.iterrows(), values)]
    groups = {}
    for group in GROUPS:
        rows = [i for i in individuals if i["group"] == group]
        if not rows:
            continue
        stored = np.array([i["stored"] for i in rows])
        robust = np.array([i["median"] for i in rows])
        groups[group] = {"n": len(rows), "stored_median": float(np.median(stored)),
                         "robust_median": float(np.median(robust)),
                         "mean_upward_bias": float(np.mean(stored - robust)),
                         "max_upward_bias": float(np.max(stored - robust)),
                         "n_walking_stored": int((stored > walking).sum()),
                         "n_walking_robust": int((robust > walking).sum()),
                         "n_near_optimal_stored": int((stored >= thr).sum()),
                         "n_near_optimal_robust": int((robust >= thr).sum())}
    bodies = mark_ties([{k: v for k, v in t.items() if k != "weights"} | _spread(v)
                        for t, v in zip(top, values[len(champions):])])
    unmeasured = [t["rank"] for t in _top_controllers(landscape, T, champions) if t["weights"] is None]
    return {"perturbation": {"relative": scale, "n": n, "seed": 0}, "walking_above": walking,
            "near_optimal_threshold": thr, "groups": groups, "top_bodies": bodies,
            "top_ranks_without_controller": unmeasured,
            "coop_vs_control": _coop_vs_control(individuals), "individuals": individuals}


def _coop_vs_control(individuals: list[dict]) -> list[dict]:
    """Per body with control-only runs: its best control-only champion against the best
    co-optimizer champion on the same body, stored and robust; a tie when the spreads overlap."""
    out = []
    control_bodies = sorted({i["body_id"] for i in individuals if i["group"] == "control-only"})
    for body in control_bodies:
        control = max((i for i in individuals if i["group"] == "control-only" and i["body_id"] == body),
                      key=lambda i: i["median"])
        coop = [i for i in individuals if i["group"] in COOPTIMIZERS and i["body_id"] == body]
        entry = {"body_id": body, "control_best_stored": max(i["stored"] for i in individuals
                                                             if i["group"] == "control-only" and i["body_id"] == body),
                 "control_best_robust": control["median"], "coop_champion_robust": None}
        if coop:
            best = max(coop, key=lambda i: i["median"])
            entry.update(coop_champion_robust=best["median"], coop_champion_stored=max(i["stored"] for i in coop),
                         control_wins_robust=bool(control["median"] > best["median"]),
                         within_noise=_overlap(control, best))
        out.append(entry)
    return out


def plot_robustness(numbers: dict, path) -> Path:
    plt = figures.pyplot()
    groups = [g for g in GROUPS if g in numbers["groups"]]
    fig, axes = plt.subplots(1, len(groups), figsize=(3.6 * len(groups), 4.2), sharey=True, squeeze=False)
    for ax, group in zip(axes[0], groups):
        rows = sorted((i for i in numbers["individuals"] if i["group"] == group), key=lambda i: -i["stored"])
        x = np.arange(len(rows))
        color = figures.color(group)
        ax.vlines(x, [i["low"] for i in rows], [i["high"] for i in rows], color=color, alpha=0.5, lw=2,
                  label=f"{numbers['perturbation']['n']} perturbations (range)")
        ax.scatter(x, [i["median"] for i in rows], color=color, s=14, zorder=3, label="median (robust)")
        ax.scatter(x, [i["stored"] for i in rows], color="k", marker="_", s=60, zorder=4, label="stored")
        ax.axhline(numbers["near_optimal_threshold"], color="k", ls=(0, (5, 4)), lw=0.8)
        ax.set_title(f"{figures.label(group)}: bias {numbers['groups'][group]['mean_upward_bias']:+.2f}", fontsize=9)
        ax.set_xlabel("run champion (by stored fitness)")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel(figures.FITNESS)
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Stored champion fitness against re-evaluation under weight perturbations of "
                 f"{numbers['perturbation']['relative']:g} (dashed: near-optimal threshold)", fontsize=9)
    fig.tight_layout()
    return figures.save(fig, path)


def robustness(landscape: Landscape, T: np.ndarray, run_dirs, out_dir) -> Result:
    numbers = robustness_numbers(landscape, T, run_dirs)
    path = plot_robustness(numbers, Path(out_dir) / "robustness.png")
    bias = "; ".join(f"{figures.label(g)} {e['mean_upward_bias']:+.2f} (walking {e['n_walking_stored']} -> "
                     f"{e['n_walking_robust']} of {e['n']}, near-optimal {e['n_near_optimal_stored']} -> "
                     f"{e['n_near_optimal_robust']})" for g, e in numbers["groups"].items())
    summary = (f"Stored run-champion fitness minus its median under {numbers['perturbation']['n']} "
               f"perturbations of {numbers['perturbation']['relative']:g} (the upward bias of a maximum "
               f"over chaotic draws), stored -> robust counts: {bias}. Of T's top {TOP_BODIES} bodies, "
               f"{top_ties_text(numbers, ' and ')}.")
    return Result("robustness", numbers, [path], summary)


def top_ties_text(numbers: dict, joiner: str = "-") -> str:
    """Which adjacent pairs of T's top bodies tie within the noise, and which ranks could not be
    re-evaluated (numbers: robustness_numbers's)."""
    ties = [f"#{b['rank']}{joiner}#{b['rank'] + 1}" for b in numbers["top_bodies"] if b.get("ties_next_within_noise")]
    text = f"{', '.join(ties)} tie within the noise" if ties else "no adjacent pair ties within the noise"
    missing = numbers.get("top_ranks_without_controller", [])
    if missing:
        text += (f" ({', '.join(f'#{r}' for r in missing)}: no stored controller, as their T comes from a "
                 f"co-optimizer's individual that is no run champion)")
    return text
