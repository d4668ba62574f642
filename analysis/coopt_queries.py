"""What the analyses read from co-optimization records: T of recorded bodies, champion groups,
per-run curves, selections replayed with other fitness values, lineages.
"""

from __future__ import annotations


import numpy as np
import pandas as pd

from analysis.inputs import CooptRecords, newborn
from analysis.landscape import COOPTIMIZERS, Landscape
from evo.coopt.records import lineage
from evo.coopt.algorithms import algorithm_spec
from evo.selection import selected_mask


def true_fitness(landscape: Landscape, T: np.ndarray, body_ids) -> np.ndarray:
    return T[landscape.index_of(body_ids)]


def champion_groups(champions: pd.DataFrame, algorithms) -> dict[str, pd.DataFrame]:
    champions = champions.sort_values(["source", "run"], kind="stable")
    return {a: champions[champions["algorithm"] == a] for a in algorithms
            if (champions["algorithm"] == a).any()}


def body_offspring(pool: pd.DataFrame, what: str) -> pd.DataFrame:
    """Each generation's new body-mutation offspring (generation >= 1, their first row), with
    their parent's ``parent_fitness`` and ``parent_body``.

    Raises:
        ValueError: naming ``what`` if a parent is not in the pool table.
    """
    parents = pool.drop_duplicates(["run", "uid"])[["run", "uid", "fitness", "body_id"]]
    parents.columns = ["run", "parent_uid", "parent_fitness", "parent_body"]
    kids = pool[(pool["mutation"] == "body") & (pool["generation"] >= 1) & newborn(pool)]
    kids = kids.merge(parents, on=["run", "parent_uid"], how="left", validate="many_to_one")
    if kids["parent_body"].isna().any():
        raise ValueError(f"{what}: body-mutation offspring whose parent is not in the pool table")
    return kids


def per_run_matrix(frame: pd.DataFrame, value: str, runs: list, n_generations: int) -> np.ndarray:
    """(len(runs), n_generations) of frame[value] per (run key, generation >= 1); NaN gaps."""
    out = np.full((len(runs), n_generations), np.nan)
    if len(frame):
        row = pd.Index(runs).get_indexer(list(zip(frame["source"], frame["run"])))
        out[row, frame["generation"].to_numpy(np.int64) - 1] = frame[value].to_numpy(np.float64)
    return out


def _replay(algorithm: str, fitness, age, cell, n_keep: int, n_elites: int, n_cells: int) -> np.ndarray:
    survivors = algorithm_spec(algorithm).optimizer.select(
        fitness, age, cell, n_keep=n_keep, n_incumbents=n_elites, n_cells=n_cells)
    return selected_mask(survivors, len(fitness))


def replay_pool(algorithm: str, pool: pd.DataFrame, fitness: np.ndarray, check_generations: int = 0):
    """Replays every selection of a pool table (generations >= 1) with other fitness values.

    Args:
        algorithm: its spec's optimizer's selection rule replays it (afpo, mip: as many kept
            as were kept; an archive's, map-elites: the incumbents are the members kept in
            generation g-1 and must be the pool's first rows).
        pool: a checked pool table (``analysis.inputs.check_pool``), sorted by run,
            generation, slot.
        fitness: float64 (len(pool),) the fitness to select on.
        check_generations: also replay generations 1..this with the recorded fitness and count
            the generations whose replay reproduces the recorded ``selected`` flags.

    Returns:
        (replayed, checks): bool (len(pool),) replayed fates (generation-0 rows copy the
        recorded flag); checks = (generations checked, generations reproduced).

    Raises:
        ValueError: if MAP-Elites incumbents are not the first rows of their pool.
    """
    run = pool["run"].to_numpy(np.int64)
    gen = pool["generation"].to_numpy(np.int64)
    uid = pool["uid"].to_numpy(np.int64)
    age = pool["age"].to_numpy(np.int64)
    cell = pool["cell"].to_numpy(np.int64)
    recorded_f = pool["fitness"].to_numpy(np.float64)
    selected = pool["selected"].to_numpy(bool)
    fitness = np.asarray(fitness, np.float64)
    archive = algorithm_spec(algorithm).archive
    n_cells = int(cell.max()) + 1 if len(cell) else 0
    replayed = selected.copy()
    starts = np.flatnonzero(np.r_[True, (run[1:] != run[:-1]) | (gen[1:] != gen[:-1])])
    ends = np.r_[starts[1:], len(pool)]
    checked = reproduced = 0
    previous = None  # (run, generation, uids kept)
    for lo, hi in zip(starts, ends):
        r, g = run[lo], gen[lo]
        kept_before = previous[2] if previous is not None and previous[0] == r and previous[1] == g - 1 else None
        previous = (r, g, uid[lo:hi][selected[lo:hi]])
        if g < 1:
            continue
        n_elites = 0
        if archive:
            if kept_before is None:
                raise ValueError(f"run {r}: generation {g - 1} is missing, so generation {g}'s elites are unknown")
            n_elites = len(kept_before)
            if set(uid[lo:lo + n_elites].tolist()) != set(kept_before.tolist()):
                raise ValueError(f"run {r}, generation {g}: the first {n_elites} pool rows are not the "
                                 f"elites kept in generation {g - 1}")
        n_keep = int(selected[lo:hi].sum())
        replayed[lo:hi] = _replay(algorithm, fitness[lo:hi], age[lo:hi], cell[lo:hi], n_keep, n_elites, n_cells)
        if g <= check_generations:
            checked += 1
            same = _replay(algorithm, recorded_f[lo:hi], age[lo:hi], cell[lo:hi], n_keep, n_elites, n_cells)
            reproduced += bool(np.array_equal(same, selected[lo:hi]))
    return replayed, (checked, reproduced)


def lineages(records: CooptRecords, body_ids) -> dict[int, dict]:
    """Per body: the lineage of its fittest co-optimized individual and of every control-only
    run champion on it ({"coop": frame or None, "coop_algorithm", "coop_fitness", "control":
    [frames]}). Reads each pool table once."""
    out = {int(b): {"coop": None, "coop_algorithm": None, "coop_fitness": -np.inf, "control": []}
           for b in body_ids}
    for source, pool in records.pools(*COOPTIMIZERS):
        rows = pool[pool["body_id"].isin(list(out)) & np.isfinite(pool["fitness"])]
        best = rows.sort_values("fitness", ascending=False, kind="stable").drop_duplicates("body_id")
        for _, row in best.iterrows():
            item = out[int(row["body_id"])]
            if row["fitness"] > item["coop_fitness"]:
                item.update(coop=lineage(pool, int(row["run"]), int(row["uid"])), coop_algorithm=source.algorithm,
                            coop_fitness=float(row["fitness"]))
    champs = records.champions()
    champs = champs[(champs["algorithm"] == "control-only") & champs["body_id"].isin(list(out))]
    for source, pool in records.pools("control-only"):
        for _, c in champs[champs["source"] == source.index].iterrows():
            out[int(c["body_id"])]["control"].append(lineage(pool, int(c["run"]), int(c["uid"])))
    return out
