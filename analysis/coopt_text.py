"""The sentences the co-optimization analyses print: test results, constant groups, the
coop-vs-control comparison.
"""

from __future__ import annotations


import numpy as np

from analysis import figures
from analysis.stats import MIN_CONTROL_RUNS, MIN_RUNS_PER_GROUP, p_text, probability_text


def constant_text(algorithm: str, s: dict) -> str:
    """'every MIP run ended on the same body (id 618, fitness -1.70)' for a constant group."""
    value = f"fitness {s['max']:.2f}"
    if s.get("n_distinct_bodies") == 1 and len(s.get("champion_body_id", [])):
        return (f"every {figures.label(algorithm)} run ended on the same body "
                f"(id {int(s['champion_body_id'][0])}, {value})")
    return f"every {figures.label(algorithm)} run's champion has the same {value}"


def test_text(test: dict, groups: dict) -> str:
    """One Mann-Whitney pair as printed: its p with the method, how many of the other group
    lie below a constant group's value, or why it was not tested."""
    pair = f"{figures.label(test['a'])}–{figures.label(test['b'])}"
    if test["p_value"] is None:
        return f"{pair} not tested: {test['reason']}"
    text = f"{pair} {p_text(test['p_value'])} ({test['method']})"
    for const in test["constant"][:1]:
        other = test["b"] if const == test["a"] else test["a"]
        v = np.asarray(groups[other], float)
        value = np.asarray(groups[const], float)[0]
        text += (f", {int((v < value).sum())} of {len(v)} {figures.label(other)} champions below "
                 f"{figures.label(const)}'s single value and {int((v > value).sum())} above")
    return text


def tests_text(numbers: dict) -> str:
    """The champions' Mann-Whitney tests as printed, constant groups named first."""
    algorithms = numbers["algorithms"]
    groups = {a: s["champion_fitness"] for a, s in algorithms.items()}
    constant = [constant_text(a, s) for a, s in algorithms.items() if s["all_same_fitness"]]
    lead = "; ".join(constant) + ". " if constant else ""
    lead = lead[:1].upper() + lead[1:]
    tests = "; ".join(test_text(t, groups) for t in numbers["mann_whitney"])
    return lead + (f"Mann-Whitney U (two-sided; exact permutation p for small groups, else tie-corrected "
                   f"normal approximation; at least {MIN_RUNS_PER_GROUP} runs a group): {tests}." if tests else "")


def value_text(value) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def p_label(p: float) -> str:
    text = probability_text(p)
    return text if text[0] in "<>" else f"= {text}"


def body_ref(b: dict) -> str:
    return f"#{b['rank']} (id {b['body_id']})"


def coop_vs_control_text(numbers: dict) -> str:
    """What the comparison shows, and which bodies lack the runs it needs."""
    bodies = numbers["bodies"]
    missing = [b for b in bodies if not b["n_control_runs"]]
    head = f"For the {numbers['n_top']} best bodies of T, the best co-optimized fitness (star) against control-only runs"
    if len(missing) == len(bodies):
        ids = ", ".join(str(b["body_id"]) for b in bodies)
        return (f"{head}: none can be compared, because --runs hold no control-only records for any of them; "
                f"the panel needs control-only runs (cli.py coopt control-only --morphology ID, at least "
                f"{MIN_CONTROL_RUNS} each) on bodies {ids}.")
    rated = [b for b in bodies if b["p_control_reaches"] is not None]
    parts = [f"{body_ref(b)} P {p_label(b['p_control_reaches'])} "
             f"({b['control_reaching']['n_reaching']} of {b['n_control_runs']} runs reach it)" for b in rated]
    text = f"{head} on the same body (dots). "
    if rated:
        text += ("P(a new control-only run reaches the co-optimized fitness), Student-t predictive from the "
                 f"control-only champions (df = n - 1): {'; '.join(parts)}; P < 0.01 for "
                 f"{numbers['n_p_below_0_01']} of {len(rated)}.")
    unrated = [f"{body_ref(b)}: {b['reason']}" + (f" ({b['n_control_runs']} runs)" if b["n_control_runs"] else "")
               for b in bodies if b["p_control_reaches"] is None]
    if unrated:
        text += " No probability for " + "; ".join(unrated) + "."
    return text + " The lineage figure traces the best co-optimized individual's ancestry."
