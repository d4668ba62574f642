"""Independent re-computation of the counterfactual-selection accuracy, to check the analysis.

``analysis.coopt_numbers.counterfactual_numbers`` replays every recorded selection with each
member's fitness replaced by T(body) and scores the fates of each generation's new offspring.
This module recomputes the same numbers from the pool tables alone, with its own plain-loop
selection rules written from docs/coopt.md and docs/analysis.md (it imports nothing from the
project's packages, ``analysis`` included, so that it checks them rather than repeats them:
``tests/test_replay_counterfactual.py`` holds it to that), and prints the largest difference
from a counterfactual.json.

Usage::

    python cli.py analyze replay-check --study studies/2x2 \\
        --counterfactual runs/analysis/counterfactual.json

or, for chosen records (a learning arm's folders, say), against no JSON::

    python cli.py analyze replay-check --landscape studies/2x2/landscape \
        --runs studies/2x2/learning/afpo-lamarckian-runs-0-4

Exits 1 if any per-generation value or mean differs by more than 1e-12 (NaN/null must match),
or if a generation replayed with the recorded fitness does not reproduce its recorded fates.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

ALGORITHMS = ("afpo", "map-elites", "mip")
KEYS = ("accuracy", "accuracy_body", "recall")
TOLERANCE = 1e-12


def read_pool(directory) -> pd.DataFrame:
    """A records directory's pool chunks (pool-*.parquet), sorted by run, generation, slot."""
    paths = sorted(Path(directory).glob("pool-*.parquet"))
    frame = pd.concat([pq.read_table(p).to_pandas() for p in paths], ignore_index=True)
    return frame.sort_values(["run", "generation", "slot"], kind="stable", ignore_index=True)


def algorithm_of(directory) -> str:
    """The algorithm named in a records directory's manifest.json."""
    manifest = json.loads((Path(directory) / "manifest.json").read_text())
    return manifest.get("algorithm") or manifest.get("config", {}).get("algorithm")


def landscape_t(landscape_dir, run_dirs) -> dict[int, float]:
    """T per body: the landscape's updated_fitness if it has one, else max(best_fitness, the
    finite best fitness of every afpo/map-elites/mip run in body_best.parquet)."""
    land = pd.concat([pq.read_table(p).to_pandas() for p in sorted(Path(landscape_dir).glob("part-*.parquet"))])
    column = "updated_fitness" if "updated_fitness" in land else "best_fitness"
    t = dict(zip(land["morphology_id"].tolist(), land[column].astype(float).tolist()))
    if column == "updated_fitness":
        return t
    for d in run_dirs:
        if algorithm_of(d) not in ALGORITHMS:
            continue
        best = pq.read_table(Path(d) / "body_best.parquet").to_pandas()
        for body, value in zip(best["body_id"].tolist(), best["best_fitness"].tolist()):
            if body not in t:
                raise ValueError(f"{d}: body {body} is not in the landscape")
            if math.isfinite(value) and (math.isnan(t[body]) or value > t[body]):
                t[body] = value
    return t


def _f(x: float) -> float:
    """Fitness as selection sees it: NaN is -inf."""
    return -math.inf if math.isnan(x) else x


def coopt_kept(fitness, age, n_keep) -> set[int]:
    """AFPO/MIP survivors: sort by (domination count, -fitness, pool index), keep n_keep; j
    dominates i iff f_i < f_j and age_i >= age_j."""
    k = len(fitness)
    count = [sum(1 for j in range(k) if fitness[j] > fitness[i] and age[j] <= age[i]) for i in range(k)]
    order = sorted(range(k), key=lambda i: (count[i], -fitness[i], i))
    return set(order[:n_keep])


def map_elites_kept(cells, fitness, n_elites) -> set[int]:
    """MAP-Elites survivors: the first n_elites members hold their cells; the rest are inserted
    in order, taking an empty cell or replacing a strictly less fit occupant."""
    occupant: dict[int, int] = {}
    for k in range(n_elites):
        if cells[k] in occupant:
            raise ValueError(f"incumbents {occupant[cells[k]]} and {k} share cell {cells[k]}")
        occupant[cells[k]] = k
    for k in range(n_elites, len(cells)):
        current = occupant.get(cells[k])
        if current is None or fitness[k] > fitness[current]:
            occupant[cells[k]] = k
    return set(occupant.values())


def replay_generation(algorithm, rows, fitness, kept_before) -> set[int]:
    """Pool indices one generation's selection keeps with these fitness values."""
    if algorithm == "map-elites":
        if kept_before is None:
            raise ValueError("the previous generation is missing")
        n = len(kept_before)
        if {r["uid"] for r in rows[:n]} != kept_before:
            raise ValueError("the pool's first rows are not the previous generation's elites")
        return map_elites_kept([r["cell"] for r in rows], fitness, n)
    return coopt_kept(fitness, [r["age"] for r in rows], sum(r["selected"] for r in rows))


def _mean(values) -> float:
    return sum(values) / len(values) if values else math.nan


def run_scores(algorithm: str, pool: pd.DataFrame, t, check_generations: int = 200):
    """Per (run, generation >= 1) scores of one pool table and the recorded-fitness check.

    Returns:
        ({(run, g): (accuracy, accuracy_body, recall)}, (generations checked, reproduced)).
    """
    scores, checked, reproduced = {}, 0, 0
    columns = ["generation", "uid", "body_id", "mutation", "fitness", "age", "cell", "selected"]
    pool = pool.sort_values(["run", "generation", "slot"], kind="stable")
    for run, frame in pool.groupby("run", sort=True):
        seen, previous = set(), (None, None)  # uids met so far; (generation, uids it kept)
        for g, group in itertools.groupby(frame[columns].to_dict("records"), key=lambda r: r["generation"]):
            rows = list(group)
            newborn = [r["uid"] not in seen for r in rows]
            seen.update(r["uid"] for r in rows)
            kept_before = previous[1] if previous[0] == g - 1 else None
            previous = (g, {r["uid"] for r in rows if r["selected"]})
            if g < 1:
                continue
            kept = replay_generation(algorithm, rows, [_f(float(t[r["body_id"]])) for r in rows], kept_before)
            if g <= check_generations:
                same = replay_generation(algorithm, rows, [_f(r["fitness"]) for r in rows], kept_before)
                checked += 1
                reproduced += same == {i for i, r in enumerate(rows) if r["selected"]}
            kids = [(i, r) for i, r in enumerate(rows) if newborn[i] and r["mutation"] in ("body", "brain")]
            if not kids:
                continue
            match = [(i in kept) == bool(r["selected"]) for i, r in kids]
            body = [m for m, (_, r) in zip(match, kids) if r["mutation"] == "body"]
            recall = [float(bool(r["selected"])) for i, r in kids if i in kept]
            scores[(int(run), int(g))] = (_mean(match), _mean(body), _mean(recall))
    return scores, (checked, reproduced)


def replay(pools: dict[str, list[pd.DataFrame]], t, check_generations: int = 200) -> dict:
    """The counterfactual numbers: per algorithm (its pool tables, one per records source) the
    per-generation curves (nanmean over runs), their nanmeans, n_runs and the record check."""
    out = {}
    for algorithm, frames in pools.items():
        rows, checks, n_gen = [], [0, 0], max(int(p["generation"].max()) for p in frames)
        for pool in frames:
            scores, (c, r) = run_scores(algorithm, pool, t, check_generations)
            checks = [checks[0] + c, checks[1] + r]
            for run in sorted(pool["run"].unique()):
                rows.append([scores.get((int(run), g), (math.nan,) * 3) for g in range(1, n_gen + 1)])
        matrix = np.array(rows, float)  # (runs, generations, 3)
        entry = {"n_runs": len(rows), "n_generations": n_gen,
                 "replay_check": {"generations": checks[0], "reproduced": checks[1]}}
        for k, key in enumerate(KEYS):
            column = matrix[:, :, k]
            curve = [_mean([v for v in column[:, g] if not math.isnan(v)]) for g in range(n_gen)]
            entry[key] = curve
            entry[f"mean_{key}"] = _mean([v for v in curve if not math.isnan(v)])
        out[algorithm] = entry
    return out


def _floats(x) -> np.ndarray:
    """A value, list or array as float64 (None, JSON's NaN, is NaN)."""
    return np.array([math.nan if v is None else v for v in np.ravel(np.array(x, object))], float)


def max_difference(mine, theirs) -> float:
    """Largest |a - b| over two values or lists; NaN against NaN is 0, NaN against a number or
    lists of different lengths are inf."""
    a, b = _floats(mine), _floats(theirs)
    if a.shape != b.shape or (np.isnan(a) != np.isnan(b)).any():
        return math.inf
    finite = ~np.isnan(a)
    return float(np.abs(a[finite] - b[finite]).max()) if finite.any() else 0.0


def study_inputs(study: Path):
    """(landscape dir, run dirs) named in the study's analysis/report.json."""
    inputs = json.loads((study / "analysis" / "report.json").read_text())["inputs"]

    def resolve(p):
        p = Path(p)
        return p if p.exists() else study / p.name
    return resolve(inputs["landscape"]), [resolve(p) for p in inputs["runs"]]


def print_means(mine: dict, theirs: dict) -> None:
    """The table of means, recomputed and from the JSON, and the recorded-fitness replay check."""
    print(f"{'algorithm':<11} {'accuracy':>9} {'acc_body':>9} {'recall':>9} | {'json acc':>9} "
          f"{'json body':>9} {'json rec':>9} | record replay (mine, json)")
    for a, e in sorted(mine.items()):
        j, check = theirs.get(a, {}), e["replay_check"]
        json_means = [_floats(j.get(f"mean_{k}"))[0] for k in KEYS]
        print(f"{a:<11} " + " ".join(f"{e[f'mean_{k}']:9.6f}" for k in KEYS) + " | "
              + " ".join(f"{v:9.6f}" for v in json_means)
              + f" | {check['reproduced']}/{check['generations']}, {j.get('replay_check')}")


def worst_difference(mine: dict, theirs: dict) -> float:
    """Prints the largest |difference| per algorithm and key; returns the largest of all."""
    worst = 0.0
    for a, e in sorted(mine.items()):
        for key in (*KEYS, *(f"mean_{k}" for k in KEYS)):
            d = max_difference(e[key], theirs[a][key]) if a in theirs else math.inf
            worst = max(worst, d)
            print(f"  {a:<11} {key:<19} max |diff| = {d:.3g}{'  <-- exceeds 1e-12' if d > TOLERANCE else ''}")
    return worst


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--study", type=Path, help="a study folder: its analysis/report.json names the inputs")
    parser.add_argument("--runs", type=Path, action="append", help="run folders instead of the study's (repeat)")
    parser.add_argument("--landscape", type=Path, help="override the landscape of report.json")
    parser.add_argument("--counterfactual", type=Path, help="counterfactual.json to check")
    parser.add_argument("--check-generations", type=int, default=200,
                        help="generations 1..N of each run replayed with the recorded fitness")
    args = parser.parse_args(argv)
    if args.study is None and not (args.runs and args.landscape):
        parser.error("give --study, or --runs with --landscape")
    landscape, runs = study_inputs(args.study) if args.study else (None, [])
    landscape, runs = args.landscape or landscape, args.runs or runs
    t = landscape_t(landscape, runs)
    pools: dict[str, list] = {}
    for d in runs:
        if algorithm_of(d) in ALGORITHMS:
            pools.setdefault(algorithm_of(d), []).append(read_pool(d))
    mine = replay(pools, t, args.check_generations)
    theirs = json.loads(args.counterfactual.read_text())["algorithms"] if args.counterfactual else {}
    print(f"T from {landscape} and {len(runs)} --runs; checking {args.counterfactual or 'the records only'}")
    print_means(mine, theirs)
    worst = worst_difference(mine, theirs) if args.counterfactual else 0.0
    failed = {a: e["replay_check"] for a, e in mine.items()
              if e["replay_check"]["reproduced"] != e["replay_check"]["generations"]}
    if failed:
        print(f"records do not replay: {failed}")
    print("AGREE" if worst <= TOLERANCE and not failed else
          f"DISAGREE (largest difference {worst:.3g}, {len(failed)} algorithm(s) not replaying)")
    return 0 if worst <= TOLERANCE and not failed else 1


if __name__ == "__main__":
    sys.exit(main())
