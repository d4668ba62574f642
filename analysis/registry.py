"""Every analysis by name, once: its title, its one-line help, what it reads and how it runs.

``cli.py analyze NAME``, ``analyze all``, the report's section titles and the parametrised
tests all come from ``ANALYSES``; a new analysis is one entry here (pyribs keeps its
schedulers' parts registered the same way). Importing this module is cheap (the CLI builds
its commands from it): each analysis imports its module when it runs.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import importlib

if TYPE_CHECKING:
    from analysis.report import Inputs
    from analysis.result import Result


@dataclasses.dataclass(frozen=True)
class Analysis:
    """One analysis.

    Attributes:
        name: its command name and the stem of its JSON file.
        title: the report's section title.
        help: one line for ``cli.py analyze NAME --help``.
        needs_records: whether it reads co-optimization records (``--runs``); one that does
            not describes the landscape as swept.
        run: (inputs, out_dir) -> Result, writing its figures.
        needs_learning: it compares runs with lifetime learning (``coopt --learning``) with
            runs without; ``analyze all`` leaves it out when no records learn.
        reads_t: its finding rests on T ranking bodies; on a T that cannot
            (``analysis.stats.t_support``) it says so in its JSON and its sentence.
        needs_whole_space: it reads every body of the design space (its distribution, the
            morphology graph, the landscape values of any mutant); on a space too large to
            enumerate, which is swept over a sample, it does not run.
    """

    name: str
    title: str
    help: str
    needs_records: bool
    run: Callable[["Inputs", Path], Result]
    needs_learning: bool = False
    reads_t: bool = False
    needs_whole_space: bool = False


def _function(name: str) -> Callable:
    """``analysis.MODULE.FUNCTION`` given as "MODULE.FUNCTION", imported on first use."""
    module, function = name.split(".")
    return getattr(importlib.import_module(f"analysis.{module}"), function)


def _on_landscape(name: str, *extra: str):
    """An analysis of the landscape as swept (``extra``: further Inputs attributes)."""
    return lambda inputs, out_dir: _function(name)(
        inputs.landscape, out_dir, *(getattr(inputs, e) for e in extra))


def _on_records(name: str, *extra: str):
    """An analysis of the landscape, T and the records."""
    return lambda inputs, out_dir: _function(name)(
        inputs.landscape, inputs.T, inputs.need_records(), out_dir, *(getattr(inputs, e) for e in extra))


def _landscape_update(inputs, out_dir):
    if not inputs.landscape.is_updated:
        inputs.need_records()
    return _function("coopt_stats.landscape_update")(inputs.landscape, inputs.update, out_dir)


def _robustness(inputs, out_dir):
    inputs.need_records()
    return _function("robustness.robustness")(inputs.landscape, inputs.T, inputs.run_dirs, out_dir)


ANALYSES: dict[str, Analysis] = {a.name: a for a in [
    Analysis("ranking", "Ranking of bodies during controller optimization",
             "Spearman correlation of each generation's fitness with the final one (all, top 50/5/1%).",
             False, _on_landscape("landscape_stats.ranking")),
    Analysis("distribution", "Distribution of the landscape's fitness",
             "Histogram of the landscape's fitness; fitness by actuator count and share.",
             False, _on_landscape("landscape_stats.distribution"), needs_whole_space=True),
    Analysis("ruggedness", "Ruggedness of the morphology-fitness landscape",
             "Local maxima and mean BFS distances on the morphology graph.",
             False, _on_landscape("landscape_stats.ruggedness", "cache_dir"), needs_whole_space=True),
    Analysis("landscape-update", "Landscape update",
             "How many bodies the runs raise, and by how much (figure and numbers).",
             True, _landscape_update, needs_whole_space=True),
    Analysis("champions", "Run champions: near-optimality and local maxima",
             "Run champions against the near-optimal threshold; are they local maxima?",
             True, _on_records("coopt_stats.champions", "cache_dir"), reads_t=True,
             needs_whole_space=True),
    Analysis("fitness-change", "Fitness change by body mutation",
             "Mean fitness change of body-mutation offspring, observed and in the landscape.",
             True, _on_records("coopt_stats.fitness_change"), reads_t=True, needs_whole_space=True),
    Analysis("counterfactual", "Counterfactual selection accuracy",
             "Selection accuracy: recorded fates against selection replayed on the landscape.",
             True, _on_records("coopt_stats.counterfactual"), reads_t=True, needs_whole_space=True),
    Analysis("morph-only", "Morphology-only evolution against co-optimization",
             "Morphology-only evolution's champions against the co-optimizers'.",
             True, _on_records("coopt_stats.morph_only"), reads_t=True, needs_whole_space=True),
    Analysis("coop-vs-control", "Co-optimization against control-only optimization",
             "The top-5 bodies: co-optimized best against control-only runs; lineages.",
             True, _on_records("coopt_stats.coop_vs_control"), reads_t=True),
    Analysis("learning", "Co-optimization with lifetime learning against without",
             "Per arm (with and without --learning): episodes, body-mutant selection accuracy, "
             "fitness change of body mutants before and after learning against T, champions.",
             True, _on_records("learning.learning"), needs_learning=True, reads_t=True,
             needs_whole_space=True),
    Analysis("robustness", "Stored fitness against re-evaluation under round-off perturbations",
             "Champions and T's best bodies re-evaluated under 1e-12 weight perturbations: "
             "robust values, upward bias of the stored ones, ties within the noise.",
             True, _robustness, reads_t=True),
]}
ALL_HELP = "Every analysis whose inputs are given, and report.html."


def analysis(name: str) -> Analysis:
    """The analysis called ``name``.

    Raises:
        ValueError: naming the choices, for an unknown name.
    """
    if name not in ANALYSES:
        raise ValueError(f"unknown analysis {name!r}; choose from {', '.join(ANALYSES)} or all")
    return ANALYSES[name]
