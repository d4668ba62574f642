"""The paper's findings side by side with a study's: one table from `analyze all` output folders.

Each finding is a row: the paper's 3x3 figure (quoted from its text) and, per study, the same
quantity read from that study's analysis JSON files (``analyze all --out DIR``), so the table in
``docs/reproduction.md`` is regenerated from committed numbers rather than copied by hand.
A study lacking an analysis gets "n/a" in that row.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

from analysis.figures import label
from analysis.landscape_stats import subset_label
from analysis.robustness import top_ties_text
from analysis.stats import p_text, probability_text
from evo.coopt.algorithms import CO_OPTIMIZERS


def _mann_whitney(numbers: dict, a: str, b: str) -> str:
    """'p = 0.21', 'p < 1e-6' (``analysis.stats.p_text``), or why the pair was not tested."""
    for test in numbers.get("mann_whitney", []):
        if {test["a"], test["b"]} == {a, b}:
            reason = test.get("reason")
            return f"not tested ({reason})" if test["p_value"] is None and reason else p_text(test["p_value"])
    return "n/a"


def _per_algorithm(numbers: dict, key: str, fmt: str = "{}") -> str:
    algorithms = numbers.get("algorithms", {})
    return " / ".join(fmt.format(algorithms[a][key]) if a in algorithms and algorithms[a][key] is not None
                      else "n/a" for a in CO_OPTIMIZERS)


def _ranking(n: dict) -> str:
    start, why = n["stays_above_0_9_from"], n.get("no_curve_reason", {})
    parts = [f"{subset_label(k)}: {why[k]}" if why.get(k)
             else f"{subset_label(k)} {'never' if start[k] is None else start[k]}"
             for k in ("top_100", "top_5", "top_1")]
    return f"Spearman ≥ 0.9 from generation: {', '.join(parts)} (of {n['n_generations']})"


def _distribution(n: dict) -> str:
    f = n["functional"]
    share = n["n_nonfunctional"] / n["n_bodies"]
    functional = (f"functional mean {f['mean']:.2f}, median {f['median']:.2f}" if f["count"]
                  else "no functional body")
    return f"{share:.0%} below {n.get('nonfunctional_below', -4.4)}; {functional}; best {n['max']:.2f}"


def _ruggedness(n: dict) -> str:
    near = n["mean_distance_to_near_optimal_local_max"]
    return (f"{n['mean_distance_to_nearest_local_max']:.2f} / {n['mean_distance_to_global_max']:.2f}"
            f" / {'n/a' if near is None else f'{near:.2f}'} ({n['n_bodies']:,} bodies, "
            f"{n['n_local_maxima']} local maxima)")


def _threshold(n: dict) -> str:
    count = n["n_near_optimal"]
    return f"{n['near_optimal_threshold']:.2f}; {count} {'body' if count == 1 else 'bodies'}"


def _updated(n: dict) -> str:
    by = n["n_updated_by_algorithm"]
    return f"{n['n_updated']:,} of {n['n_bodies']:,} (" + " / ".join(
        f"{by.get(a, 0):,}" for a in CO_OPTIMIZERS) + ")"


def _champions_near_optimal(n: dict) -> str:
    return _per_algorithm(n, "n_reaching_near_optimal") + " of " + _per_algorithm(n, "n_runs")


def _champion_tests(n: dict) -> str:
    medians = _per_algorithm(n, "median", "{:.2f}")
    return (f"medians {medians}; AFPO–MAP-Elites {_mann_whitney(n, 'afpo', 'map-elites')}, "
            f"AFPO–MIP {_mann_whitney(n, 'afpo', 'mip')}, "
            f"MAP-Elites–MIP {_mann_whitney(n, 'map-elites', 'mip')}")


def _local_maxima(n: dict) -> str:
    return _per_algorithm(n, "n_local_maxima") + " of " + _per_algorithm(n, "n_runs")


def _morph_only(n: dict) -> str:
    algorithms = n["algorithms"]
    if "morph-only" not in algorithms:
        return "n/a"
    mo = algorithms["morph-only"]
    centre = (f"every run on the same body (fitness {mo['max']:.2f})" if mo.get("n_distinct_bodies") == 1
              else f"every run the same fitness ({mo['max']:.2f})" if mo.get("all_same_fitness")
              else f"median {mo['median']:.2f}")
    return (f"{centre}, {mo['n_reaching_near_optimal']} of {mo['n_runs']} near-optimal; vs "
            + ", ".join(f"{label(a)} {_mann_whitney(n, a, 'morph-only')}" for a in CO_OPTIMIZERS))


def _fitness_change(n: dict) -> str:
    algorithms = n["algorithms"]
    return " / ".join(
        f"{algorithms[a]['mean_observed']:.2f} vs {algorithms[a]['mean_true']:.2f}"
        if a in algorithms and None not in (algorithms[a]["mean_observed"], algorithms[a]["mean_true"])
        else "n/a" for a in CO_OPTIMIZERS) + " (observed vs landscape)"


def _counterfactual(n: dict) -> str:
    return (_per_algorithm(n, "mean_accuracy", "{:.2f}") + "; body mutants "
            + _per_algorithm(n, "mean_accuracy_body", "{:.2f}"))


def _coop_vs_control(n: dict) -> str:
    """Older outputs (a t distribution fit) lack ``n_with_p``; they are read as they are."""
    if "n_with_p" not in n:
        return f"{n['n_p_below_0_01']} of {n['n_with_control_runs']} bodies with P(control-only ≥ co-op) < 0.01"
    if not n["n_with_p"]:
        return (f"no probability: no top-{n['n_top']} body has at least {n['min_control_runs']} "
                "control-only runs and a co-optimized value")
    ps = ", ".join(probability_text(b["p_control_reaches"]) for b in n["bodies"] if b["p_control_reaches"] is not None)
    return (f"{n['n_p_below_0_01']} of {n['n_with_p']} bodies with P(control-only ≥ co-op) < 0.01 "
            f"(Student-t predictive: {ps})")


def _robust_counts(n: dict) -> str:
    """Near-optimal and walking champions counted on robust values, stored values in brackets."""
    g = n["groups"]
    near = " / ".join(f"{g[a]['n_near_optimal_robust']} [{g[a]['n_near_optimal_stored']}]" if a in g else "n/a"
                      for a in CO_OPTIMIZERS)
    walk = " / ".join(f"{g[a]['n_walking_robust']} [{g[a]['n_walking_stored']}]" if a in g else "n/a"
                      for a in CO_OPTIMIZERS)
    return f"near-optimal {near}; walking {walk} (robust [stored])"


def _robust_bias(n: dict) -> str:
    g = n["groups"]
    bias = " / ".join(f"{g[a]['mean_upward_bias']:+.2f}" if a in g else "n/a" for a in CO_OPTIMIZERS)
    control = f"; control-only {g['control-only']['mean_upward_bias']:+.2f}" if "control-only" in g else ""
    return f"{bias}{control}; T's top 5: {top_ties_text(n)}"


# (finding, the paper's 3x3 value, analysis file, how a study's value reads from it)
FINDINGS: list[tuple[str, str, str, Callable[[dict], str]]] = [
    ("Ranking: the whole landscape converges, the best bodies do not",
     "flat region at 1 for all bodies; none for the top ones", "ranking", _ranking),
    ("Fitness distribution (as swept)", "mean -2.99, median -3.12 of functional; best 2.35",
     "distribution", _distribution),
    ("Ruggedness: mean distance to nearest local max / global max / near-optimal local max",
     "1.93 / 7.08 / 5.49", "ruggedness", _ruggedness),
    ("Bodies raised by co-optimization (AFPO / MAP-Elites / MIP)",
     "94,201 (20,249 / 50,249 / 23,703)", "landscape-update", _updated),
    ("Near-optimal threshold of T (min + 0.7 range); bodies above", "2.53; 308 bodies",
     "champions", _threshold),
    ("Run champions near-optimal (AFPO / MAP-Elites / MIP)", "17 / 22 / 13 of 100", "champions",
     _champions_near_optimal),
    ("Champion fitness: AFPO ≈ MAP-Elites, MIP worse (Mann–Whitney U)",
     "AFPO–MAP-Elites p ≫ 0.05", "champions", _champion_tests),
    ("Run champions that are local maxima (AFPO / MAP-Elites / MIP)", "22 / 62 / 43 of 100",
     "champions", _local_maxima),
    ("Morphology-only evolution beats co-optimization", "significantly better, consistently "
     "near-optimal", "morph-only", _morph_only),
    ("Mean fitness change of body mutants, observed vs landscape (AFPO / MAP-Elites / MIP)",
     "observed drop larger than the landscape's", "fitness-change", _fitness_change),
    ("Counterfactual selection accuracy (AFPO / MAP-Elites / MIP)",
     "all eliminate promising bodies at high rates; AFPO best", "counterfactual", _counterfactual),
    ("Co-optimization beats control-only on the top-5 bodies of T", "2 of 5",
     "coop-vs-control", _coop_vs_control),
    ("Run champions, robust: median of 16 re-evaluations under 1e-12 weight perturbations "
     "(AFPO / MAP-Elites / MIP)", "not measured", "robustness", _robust_counts),
    ("Upward bias of stored champion fitness over its robust value (AFPO / MAP-Elites / MIP)",
     "not measured", "robustness",
     _robust_bias),
]


def study_value(analysis_dir, name: str, read: Callable[[dict], str]) -> str:
    """One finding of one study, or "n/a" when its analysis did not run."""
    path = Path(analysis_dir) / f"{name}.json"
    if not path.exists():
        return "n/a"
    try:
        return read(json.loads(path.read_text()))
    except (KeyError, TypeError, ZeroDivisionError) as e:
        raise ValueError(f"{path}: not an `analyze {name}` output ({e!r} missing)") from None


def findings_table(studies: dict[str, Path]) -> str:
    """The markdown table: one row per finding, the paper's column, then one column per study.

    Args:
        studies: column label -> an `analyze all --out` directory.
    """
    for study, directory in studies.items():
        if not Path(directory).is_dir():
            raise ValueError(f"{directory}: no such analysis directory (study {study!r})")
    header = ["finding", "paper (3x3)", *studies]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for finding, paper, name, read in FINDINGS:
        cells = [finding, paper, *(study_value(d, name, read) for d in studies.values())]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
