"""The co-optimization analyses of ``analyze``: champions, fitness-change, counterfactual,
morph-only, coop-vs-control and the landscape update, each composing its numbers
(``coopt_numbers``), figures (``coopt_figures``) and summary (``coopt_text``) into a ``Result``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis import figures
from analysis.coopt_figures import (plot_champion_local_maxima, plot_coop_vs_control, plot_counterfactual,
                                    plot_fitness_change, plot_lineages, plot_update, violins)
from analysis.coopt_numbers import (champions_numbers, coop_vs_control_numbers, counterfactual_numbers,
                                    fitness_change_numbers, morph_only_numbers, update_numbers)
from analysis.coopt_queries import lineages
from analysis.coopt_text import coop_vs_control_text, tests_text, value_text
from analysis.inputs import CooptRecords
from analysis.landscape import Landscape, Update
from analysis.landscape_stats import complete_graph
from analysis.result import Result


def champions(landscape: Landscape, T: np.ndarray, records: CooptRecords, out_dir, cache_dir=None) -> Result:
    g = complete_graph(landscape, cache_dir)
    numbers = champions_numbers(landscape, T, records.champions(), g)
    if not numbers["algorithms"]:
        raise ValueError("no afpo, map-elites or mip records among --runs")
    out_dir = Path(out_dir)
    groups = {a: s["champion_fitness"] for a, s in numbers["algorithms"].items()}
    reach = ", ".join(f"{figures.label(a)} {s['n_reaching_near_optimal']} of {s['n_runs']}"
                      for a, s in numbers["algorithms"].items())
    paths = [violins(groups, numbers["mann_whitney"], numbers["near_optimal_threshold"],
                      f"Run champions (reaching the threshold: {reach})", out_dir / "champions.png"),
             plot_champion_local_maxima(numbers, out_dir / "champions-local-maxima.png")]
    lm = ", ".join(f"{figures.label(a)} {s['n_local_maxima']}" for a, s in numbers["algorithms"].items())
    summary = (f"Run champions' fitness against the near-optimal threshold {numbers['near_optimal_threshold']:.2f} "
               f"of the updated landscape ({numbers['n_near_optimal']:,} bodies reach it); runs reaching it: {reach}. "
               f"Champions that are local maxima of the morphology space: {lm}. {tests_text(numbers)} "
               "Stars mark p < 0.05 / 0.01 / 0.001.")
    return Result("champions", numbers, paths, summary)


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


def counterfactual(landscape, T, records: CooptRecords, out_dir, window: int | None = None) -> Result:
    numbers = counterfactual_numbers(landscape, T, records)
    if not numbers["algorithms"]:
        raise ValueError("no afpo, map-elites or mip records among --runs")
    path = plot_counterfactual(numbers, Path(out_dir) / "counterfactual.png", window)
    parts = "; ".join(f"{figures.label(a)} {value_text(e['mean_accuracy'])} (body mutants {value_text(e['mean_accuracy_body'])})"
                      for a, e in numbers["algorithms"].items())
    summary = ("How often a new offspring's fate (kept or eliminated) matches the fate it would have had if "
               f"selection had seen each body's landscape fitness T: {parts}.")
    return Result("counterfactual", numbers, [path], summary)


def morph_only(landscape, T, records: CooptRecords, out_dir) -> Result:
    numbers = morph_only_numbers(T, records.champions())
    if "morph-only" not in numbers["algorithms"]:
        raise ValueError("no morph-only records among --runs")
    groups = {a: s["champion_fitness"] for a, s in numbers["algorithms"].items()}
    path = violins(groups, numbers["mann_whitney"], numbers["near_optimal_threshold"],
                    "Run champions: co-optimization vs morphology-only evolution on the landscape",
                    Path(out_dir) / "morph-only.png")
    s = numbers["algorithms"]["morph-only"]
    tests = [t for t in numbers["mann_whitney"] if "morph-only" in (t["a"], t["b"])]
    summary = (f"Morphology-only evolution (fitness read from the landscape) reaches the near-optimal threshold in "
               f"{s['n_reaching_near_optimal']} of {s['n_runs']} runs. "
               + tests_text({"algorithms": numbers["algorithms"], "mann_whitney": tests}))
    return Result("morph-only", numbers, [path], summary)


def coop_vs_control(landscape, T, records: CooptRecords, out_dir) -> Result:
    numbers = coop_vs_control_numbers(landscape, T, records)
    found = lineages(records, [b["body_id"] for b in numbers["bodies"]])
    out_dir = Path(out_dir)
    paths = [plot_coop_vs_control(numbers, landscape.grid, out_dir / "coop-vs-control.png")]
    lineage_path = plot_lineages(found, numbers, landscape.grid, out_dir / "coop-vs-control-lineage.png")
    if lineage_path is not None:
        paths.append(lineage_path)
    return Result("coop-vs-control", numbers, paths, coop_vs_control_text(numbers))


def landscape_update(landscape: Landscape, update: Update, out_dir) -> Result:
    numbers = update_numbers(landscape, update)
    path = plot_update(landscape, update, Path(out_dir) / "landscape-update.png")
    by = ", ".join(f"{n:,} by {figures.label(a)}" for a, n in numbers["n_updated_by_algorithm"].items())
    summary = (f"The landscape update raises {numbers['n_updated']:,} bodies to the best fitness a co-optimization "
               f"run observed ({by or 'none'}); the best body goes from {numbers['initial_max']:.2f} to "
               f"{numbers['updated_max']:.2f}.")
    return Result("landscape-update", numbers, [path], summary)
