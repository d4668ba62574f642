"""Co-optimization records: the pool table, champions, per-body bests, manifest; writers and readers.

A co-optimization directory (``cli.py coopt ... --out DIR``) is a record store
(``evo.store``) holding:

* ``manifest.json``: format "voxtaichi-coopt", ``format_version`` (the schema version), kind
  "coopt", the algorithm, the full configuration (seed, grid, pop_size, generations, ...),
  the run indices, the evaluator, ``complete`` (all runs finished) and, for morph-only, the
  landscape read and a digest of its fitness values.
* ``pool-<lo>-<hi>.parquet``: the **pool table** for generations lo..hi-1 of every run, one row
  per pool member per run per generation, exactly what selection saw:

  ==========  =======  =====================================================================
  column      type     meaning
  ==========  =======  =====================================================================
  algorithm   string   "afpo", "mip", "map-elites", "morph-only" or "control-only"
  run         int64    run index
  generation  int64    0 = the initial individuals; g >= 1 = the g-th selection
  slot        int64    position in the pool (see below)
  uid         int64    individual id, unique within a run (a per-run counter)
  parent_uid  int64    the parent's uid; -1 for initial and random individuals
  body_id     int64    base-5 morphology id (``voxtaichi.morphology``)
  mutation    string   "initial", "random", "body" or "brain": how the individual was made
  fitness     float64  its evaluated fitness (NaN for a failed evaluation)
  age         int64    its age as selection saw it
  cell        int64    MAP-Elites archive cell, -1 for the other algorithms
  selected    bool     kept in the population / archive after this generation's selection
  ==========  =======  =====================================================================

  Pool order: AFPO, MIP and the treatments: the ``pop_size`` parents (ages already grown, in
  the previous selection's order), their offspring in parent order, then the random
  individuals; MAP-Elites: the elites before insertion (cell order), then the offspring (elite
  order), then the random individuals, in insertion order. Generation 0 holds the initial
  individuals. ``evo.selection.coopt_select(fitness, age, pop_size)`` (AFPO family) or
  ``map_elites_select(cell, fitness, n_cells, n_elites)`` (n_elites = the rows of the
  generation whose individual was already in the previous one, ``new_member_mask``) on a
  generation's rows reproduces ``selected``.
* ``champions.parquet`` (when complete): per run the best individual at the end, with its
  controller (float64, re-evaluates bit for bit).
* ``body_best.parquet`` (when complete): per run and body the best fitness observed.
* ``checkpoint.npz``: the full state of every run (including random generators) after the
  last stored generation, for resuming; not a record.

This module needs only numpy, pandas and pyarrow (``analysis`` imports it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from evo import store
from evo.population import MUTATIONS, NO_PARENT

FORMAT = "voxtaichi-coopt"
FORMAT_VERSION = 2  # 2: ``generations`` counts the initial population, as the sweep does


def _counting_the_initial_population(manifest: dict) -> dict:
    """A format-1 manifest, whose ``generations`` (and ``extended_from``) counted the
    generations after the initial one, in format 2's terms; the records are unchanged."""
    config = manifest.get("config")
    if not isinstance(config, dict) or type(config.get("generations")) is not int:
        return manifest  # left for the field checks to name
    lengths = manifest.get("extended_from", [])
    return {**manifest, "config": {**config, "generations": config["generations"] + 1},
            **({"extended_from": [n + 1 if type(n) is int else n for n in lengths]}
               if isinstance(lengths, list) else {})}
KIND = "coopt"
POOL_PREFIX = "pool"
CHAMPIONS = "champions.parquet"
BODY_BEST = "body_best.parquet"
CHECKPOINT = "checkpoint.npz"

POOL_COLUMNS = {
    "algorithm": pa.string(), "run": pa.int64(), "generation": pa.int64(), "slot": pa.int64(),
    "uid": pa.int64(), "parent_uid": pa.int64(), "body_id": pa.int64(), "mutation": pa.string(),
    "fitness": pa.float64(), "age": pa.int64(), "cell": pa.int64(), "selected": pa.bool_(),
}
# with lifetime learning (``evo.coopt.learning``) the pool table also holds, per row: the
# fitness before learning (NaN for an individual that did not learn in that generation:
# survivors and non-learners) and the episodes spent on it in that generation (its evaluation
# and its learning; 0 for a survivor), so a run's cost is the sum of its rows
LEARNING_COLUMNS = {"fitness_before_learning": pa.float64(), "episodes": pa.int64()}
CHAMPION_COLUMNS = {
    "algorithm": pa.string(), "run": pa.int64(), "uid": pa.int64(), "body_id": pa.int64(),
    "fitness": pa.float64(), "weights": pa.list_(pa.float64()),
}
BODY_BEST_COLUMNS = {"run": pa.int64(), "body_id": pa.int64(), "best_fitness": pa.float64()}
MANIFEST_FIELDS = {"kind": str, "algorithm": str, "config": dict, "runs": list, "evaluator": (str, None),
                   "complete": bool}
POOL_HINT = (f"move it aside together with {CHECKPOINT} and rerun the same command: the run "
             "restarts at generation 0, rewrites this chunk and checks every stored chunk "
             "against its recomputation")
FINAL_HINT = "move it aside and rerun the same command: it is rewritten from the stored state"


class CooptFileError(store.RecordFileError):
    """A co-optimization directory or file is missing, corrupt, foreign or incomplete."""


def _strings(codes: np.ndarray, names) -> pa.Array:
    """int codes -> string array (through a dictionary: no Python objects per row)."""
    dictionary = pa.DictionaryArray.from_arrays(pa.array(np.asarray(codes, np.int32)),
                                                pa.array(list(names), pa.string()))
    return dictionary.cast(pa.string())


def pool_columns(manifest: dict) -> dict:
    """The pool table's columns in the records ``manifest`` describes (``LEARNING_COLUMNS``
    added when its runs learn)."""
    learning = isinstance(manifest.get("config"), dict) and "learning" in manifest["config"]
    return {**POOL_COLUMNS, **LEARNING_COLUMNS} if learning else POOL_COLUMNS


def pool_table(*, algorithm: str, run, generation, slot, uid, parent_uid, body_id, mutation,
               fitness, age, cell, selected, fitness_before_learning=None,
               episodes=None) -> pa.Table:
    """Builds pool-table rows (columns as documented above).

    Args:
        algorithm: the algorithm name, the same on every row.
        run, generation, slot, uid, parent_uid, body_id, age, cell: int (n,).
        mutation: int (n,) codes into ``evo.population.MUTATIONS``.
        fitness: float64 (n,).
        selected: bool (n,).
        fitness_before_learning, episodes: float64 and int (n,), given together, for runs
            that learn (``LEARNING_COLUMNS``).
    """
    def ints(values):
        return pa.array(np.asarray(values, np.int64))
    n = len(np.asarray(run))
    learning = {} if episodes is None else {
        "fitness_before_learning": pa.array(np.asarray(fitness_before_learning, np.float64)),
        "episodes": ints(episodes)}
    return pa.table({
        "algorithm": _strings(np.zeros(n, np.int32), [algorithm]), "run": ints(run),
        "generation": ints(generation), "slot": ints(slot), "uid": ints(uid),
        "parent_uid": ints(parent_uid), "body_id": ints(body_id),
        "mutation": _strings(mutation, MUTATIONS),
        "fitness": pa.array(np.asarray(fitness, np.float64)), "age": ints(age),
        "cell": ints(cell), "selected": pa.array(np.asarray(selected, bool)), **learning,
    }, schema=pa.schema({**POOL_COLUMNS, **(LEARNING_COLUMNS if learning else {})}.items()))


def champions_table(*, algorithm: str, run, uid, body_id, fitness, weights) -> pa.Table:
    """Champion rows: int (n,) run/uid/body_id, float64 (n,) fitness, float64 (n, W) weights."""
    weights = np.ascontiguousarray(weights, np.float64)
    n = len(weights)
    return pa.table({
        "algorithm": _strings(np.zeros(n, np.int32), [algorithm]),
        "run": pa.array(np.asarray(run, np.int64)), "uid": pa.array(np.asarray(uid, np.int64)),
        "body_id": pa.array(np.asarray(body_id, np.int64)),
        "fitness": pa.array(np.asarray(fitness, np.float64)),
        "weights": store.list_column(weights, n, pa.float64()),
    }, schema=pa.schema(CHAMPION_COLUMNS.items()))


def pool_chunks(directory) -> list[tuple[int, int, Path]]:
    """Stored pool chunks as (first generation, last generation + 1, path), in order.

    Raises:
        CooptFileError: if two chunks overlap.
    """
    return store.range_chunks(directory, POOL_PREFIX, CooptFileError)


def pool_chunk_name(lo: int, hi: int) -> str:
    """File name of the pool chunk of generations lo..hi-1."""
    return store.range_chunk_name(POOL_PREFIX, lo, hi)


def read_coopt_manifest(directory) -> dict:
    """The manifest of a co-optimization directory.

    Returns:
        dict with at least ``format``, ``format_version``, ``kind`` ("coopt"), ``algorithm``,
        ``config`` (CooptConfig fields), ``runs`` (run indices), ``evaluator`` and ``complete``.

    Raises:
        CooptFileError: if the directory or its manifest is missing, or not co-opt records.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise CooptFileError(f"{directory}: no such co-optimization directory")
    manifest = store.read_manifest(directory, format=FORMAT, version=FORMAT_VERSION,
                                   error=CooptFileError, fields=MANIFEST_FIELDS,
                                   upgrades={1: _counting_the_initial_population})
    if manifest is None:
        raise CooptFileError(f"{directory}: no {store.MANIFEST}; not a co-optimization directory")
    if manifest["kind"] != KIND:
        raise CooptFileError(f"{directory / store.MANIFEST}: kind {manifest.get('kind')!r}, "
                             f"expected {KIND!r}")
    runs = manifest["runs"]
    if not runs or any(type(r) is not int or r < 0 for r in runs) or sorted(set(runs)) != runs:
        raise CooptFileError(f"{directory / store.MANIFEST}: runs {runs!r:.60} are not increasing "
                             "run indices; the manifest is corrupt: restore it from a copy or use "
                             "a new directory")
    return manifest


def check_pool_rows(path, table: pa.Table, lo: int, hi: int, manifest: dict) -> None:
    """Checks pool rows of generations lo..hi-1 (any selection of columns, with the keys).

    Sorted by (run, generation, slot), slots 0..n-1 per generation, every generation of the
    chunk present, the manifest's algorithm and runs, known mutations, no nulls or infinities
    (NaN fitness is a failed evaluation).

    Raises:
        CooptFileError: naming the file and the first bad value.
    """
    store.check_values(path, table, CooptFileError, POOL_HINT, keys=["run", "generation", "slot"],
                       minimum={"run": 0, "generation": lo, "slot": 0, "uid": 0,
                                "parent_uid": NO_PARENT, "body_id": 0, "age": 0, "cell": -1,
                                **({"episodes": 0} if "episodes" in table.column_names else {})},
                       finite=[c for c in ("fitness", "fitness_before_learning") if c in table.column_names],
                       nan_ok=["fitness", "fitness_before_learning"], one_value=["algorithm"])
    if not len(table):
        return
    generation, slot = table["generation"].to_numpy(), table["slot"].to_numpy()
    run = table["run"].to_numpy()
    problem = None
    if generation.max() >= hi or len(np.unique(generation)) != hi - lo:
        problem = f"holds generations {np.unique(generation)[:4].tolist()}..., not {lo}..{hi - 1}"
    elif not np.isin(run, manifest["runs"]).all():
        problem = f"holds run {run[~np.isin(run, manifest['runs'])][0]}, not of the manifest"
    elif "algorithm" in table.column_names and table["algorithm"][0].as_py() != manifest["algorithm"]:
        problem = f"rows of algorithm {table['algorithm'][0]}, the manifest's is {manifest['algorithm']!r}"
    elif "mutation" in table.column_names and not np.isin(
            table["mutation"].to_numpy(zero_copy_only=False), MUTATIONS).all():
        problem = f"a mutation other than {list(MUTATIONS)}"
    else:
        first = np.r_[True, (run[1:] != run[:-1]) | (generation[1:] != generation[:-1])]
        if (slot[first] != 0).any() or (slot[1:][~first[1:]] != slot[:-1][~first[1:]] + 1).any():
            problem = "slots that do not count 0, 1, 2, ... in every generation"
    if problem:
        raise CooptFileError(f"{path}: {problem}; {POOL_HINT}")


def stored_generations(directory) -> int:
    """Generations 0..n-1 stored contiguously in the pool chunks (n; 0 if none).

    Raises:
        CooptFileError: if the chunks leave a gap.
    """
    end = 0
    for lo, hi, path in pool_chunks(directory):
        if lo != end:
            raise CooptFileError(f"{path}: starts at generation {lo}, but generations "
                                 f"{end}..{lo - 1} are missing")
        end = hi
    return end


def _require_complete(directory, manifest: dict, what: str) -> None:
    if not manifest.get("complete"):
        raise CooptFileError(f"{directory}: the co-optimization is not finished, so it has no "
                             f"{what} yet (resume it with the same command)")


def load_pool(directory, columns=None, runs=None, allow_partial: bool = False) -> pd.DataFrame:
    """The pool table of a co-optimization directory, sorted by (run, generation, slot).

    Args:
        directory: the --out directory of ``cli.py coopt``.
        columns: column names to load (default: all).
        runs: load only these run indices (default: all).
        allow_partial: also load an unfinished invocation (its stored generations);
            otherwise an unfinished one raises.

    Returns:
        DataFrame with the columns documented in this module; ``algorithm`` and ``mutation``
        are Python strings. ``frame.attrs["generations"]`` is the number of generations
        stored (0..n-1).

    Raises:
        CooptFileError: if the directory is not co-opt records, is unfinished (unless
            allow_partial), or a chunk is corrupt or foreign.
    """
    manifest = read_coopt_manifest(directory)
    if not allow_partial:
        _require_complete(directory, manifest, "complete pool table")
    n_generations = stored_generations(directory)
    paths = [path for _, _, path in pool_chunks(directory)]
    schema = pool_columns(manifest)
    columns = list(schema) if columns is None else list(columns)
    unknown = [c for c in columns if c not in schema]
    if unknown:
        raise CooptFileError(f"no pool column(s) {unknown}; the columns are {list(schema)}")
    if not paths:
        frame = pa.schema(schema.items()).empty_table().select(columns).to_pandas()
    else:
        table = read_pool_chunks(directory, manifest, columns,
                                 None if runs is None else [("run", "in", [int(r) for r in runs])])
        if len(paths) > 1:
            order = pc.sort_indices(table, [("run", "ascending"), ("generation", "ascending"),
                                            ("slot", "ascending")])
            table = table.take(order)
        frame = table.select(columns).to_pandas()
    frame.attrs["generations"] = n_generations
    return frame


def read_pool_chunks(directory, manifest: dict, columns=None, filters=None) -> pa.Table:
    """``columns`` (default: all) of every pool chunk, each chunk's rows checked, in file order.

    Raises:
        CooptFileError: naming the first unreadable or bad chunk.
    """
    chunks = pool_chunks(directory)
    schema = pool_columns(manifest)
    columns = list(schema) if columns is None else list(columns)
    store.check_chunks([p for _, _, p in chunks], schema, what="pool chunk",
                       error=CooptFileError, hint=POOL_HINT)
    bounds = {path: (lo, hi) for lo, hi, path in chunks}
    keys = [k for k in ("run", "generation", "slot") if k not in columns]
    if not chunks:
        return pa.schema(schema.items()).empty_table().select(columns + keys)
    return store.read_tables(
        [p for _, _, p in chunks], columns + keys, CooptFileError, filters,
        check=lambda path, table: check_pool_rows(path, table, *bounds[path], manifest),
        hint=POOL_HINT)


def _final_table(directory, name: str, columns: dict, what: str, **rules) -> pa.Table:
    """A table written when the invocation finished, checked against its schema and ``rules``
    (``store.check_values``)."""
    directory = Path(directory)
    manifest = read_coopt_manifest(directory)
    _require_complete(directory, manifest, what)
    path = directory / name
    store.check_schema(path, columns, what=what, error=CooptFileError, hint=FINAL_HINT)
    table = store.read_tables([path], list(columns), CooptFileError, hint=FINAL_HINT, check=lambda
                              p, t: store.check_values(p, t, CooptFileError, FINAL_HINT, **rules))
    runs = np.unique(table["run"].to_numpy()).tolist()
    if runs != manifest["runs"]:
        raise CooptFileError(f"{path}: holds runs {runs[:5]}, the manifest {manifest['runs'][:5]}; "
                             f"{FINAL_HINT}")
    return table


def load_champions(directory) -> pd.DataFrame:
    """Per run the best individual at the end, sorted by run.

    Returns:
        DataFrame with ``algorithm, run, uid, body_id, fitness, weights``; ``weights`` holds
        one float64 NumPy array (W,) per row (W = 0 for morph-only), exactly the evaluated
        controller (``np.stack(frame.weights)`` gives (runs, W)).

    Raises:
        CooptFileError: if the invocation is unfinished or the file is corrupt.
    """
    table = _final_table(directory, CHAMPIONS, CHAMPION_COLUMNS, "champions table", keys=["run"],
                         minimum={"run": 0, "uid": 0, "body_id": 0}, finite=["fitness", "weights"],
                         nan_ok=["fitness"], one_value=["algorithm"], equal_lengths=["weights"])
    frame = table.drop_columns(["weights"]).to_pandas()
    weights = table["weights"].combine_chunks()
    values = weights.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
    bounds = np.asarray(weights.offsets)
    frame["weights"] = [values[a:b].copy() for a, b in zip(bounds[:-1], bounds[1:])]
    return frame.sort_values("run", ignore_index=True)


def _champion_row(directory, run: int) -> tuple[dict, pd.Series]:
    """(manifest, champions-table row) of one run.

    Raises:
        CooptFileError: no such run in the records, or the invocation is unfinished.
    """
    manifest = read_coopt_manifest(directory)
    champions = load_champions(directory)
    rows = champions[champions["run"] == run]
    if not len(rows):
        runs = champions["run"].tolist()
        raise CooptFileError(f"{directory}: no run {run} (its runs: {runs[:10]}"
                             f"{' ...' if len(runs) > 10 else ''})")
    return manifest, rows.iloc[0]


def read_champion(directory, run: int) -> tuple[str, int, np.ndarray, float]:
    """One run's champion, to watch or re-evaluate: (grid, body id, flat weights, fitness).

    Raises:
        CooptFileError: no such run in the records, the invocation is unfinished, or the
            records hold no controllers (morph-only evolves bodies alone).
    """
    manifest, row = _champion_row(directory, run)
    if not len(row["weights"]):
        raise CooptFileError(f"{directory}: {manifest['algorithm']} records hold no controllers "
                             "(its fitness is read from a landscape)")
    return (str(manifest["config"]["grid"]), int(row["body_id"]), np.asarray(row["weights"], np.float64),
            float(row["fitness"]))


def lineage(pool: pd.DataFrame, run: int, uid: int) -> pd.DataFrame:
    """Ancestry of one individual, oldest first: its first pool row and those of its ancestors
    (columns of the pool table; ``generation`` is when each was created).

    Raises:
        ValueError: if an ancestor is missing from the pool table.
    """
    rows = pool[pool["run"] == run].drop_duplicates("uid").set_index("uid")
    chain, current = [], int(uid)
    while current != -1:
        if current not in rows.index:
            raise ValueError(f"run {run}: individual {current} is not in the pool table")
        chain.append(current)
        current = int(rows.at[current, "parent_uid"])
        if len(chain) > len(rows):
            raise ValueError(f"run {run}: the parent links of individual {uid} form a cycle")
    return rows.loc[chain[::-1]].reset_index()


def lineage_bodies(directory, run: int) -> tuple[tuple[int, int], list[tuple[int, int]]]:
    """The bodies a run's champion descends through, oldest first: (grid shape, [(body id,
    generation it first appeared in the lineage)]), consecutive repeats merged.

    Raises:
        CooptFileError: as ``read_champion``; ValueError: if an ancestor is missing.
    """
    from voxtaichi.morphology import parse_grid

    manifest, row = _champion_row(directory, run)
    line = lineage(load_pool(directory, runs=[run]), run, int(row["uid"]))
    bodies, generations = line["body_id"].to_numpy(np.int64), line["generation"].to_numpy(np.int64)
    keep = np.r_[True, bodies[1:] != bodies[:-1]]
    return parse_grid(str(manifest["config"]["grid"])), [(int(b), int(g)) for b, g in
                                                           zip(bodies[keep], generations[keep])]


def load_body_best(directory) -> pd.DataFrame:
    """Per run and body, the best fitness observed (columns ``run, body_id, best_fitness``).

    Sorted by (run, body_id); NaN where every evaluation of the body failed.

    Raises:
        CooptFileError: if the invocation is unfinished or the file is corrupt.
    """
    return _final_table(directory, BODY_BEST, BODY_BEST_COLUMNS, "body-best table",
                        keys=["run", "body_id"], minimum={"run": 0, "body_id": 0},
                        finite=["best_fitness"], nan_ok=["best_fitness"]).to_pandas()


def body_best_table(pool: pa.Table | pd.DataFrame) -> pa.Table:
    """(run, body_id) -> best fitness over pool rows (NaN only if all are NaN), sorted.

    Every evaluated individual appears in the pool of the generation it was made in, so the
    pool table alone gives every body's best observed fitness.
    """
    if isinstance(pool, pd.DataFrame):
        pool = pa.Table.from_pandas(pool[["run", "body_id", "fitness"]], preserve_index=False)
    grouped = pool.select(["run", "body_id", "fitness"]).group_by(["run", "body_id"]).aggregate(
        [("fitness", "max")])
    table = grouped.rename_columns({"fitness_max": "best_fitness"}).select(
        ["run", "body_id", "best_fitness"])
    return table.sort_by([("run", "ascending"), ("body_id", "ascending")])


def new_member_mask(pool: pd.DataFrame) -> np.ndarray:
    """bool (rows,): whether each pool row is new in its generation (not a parent or elite).

    A row is new exactly when its (run, uid) appears in no earlier generation: the initial
    individuals of generation 0, and the offspring and random individuals of later ones. The
    rows that are not new are the leading incumbent slots (AFPO parents, MAP-Elites elites).
    """
    keys = pd.DataFrame({"run": pool["run"].to_numpy(), "uid": pool["uid"].to_numpy(),
                         "generation": pool["generation"].to_numpy()})
    first = keys.groupby(["run", "uid"], sort=False)["generation"].transform("min").to_numpy()
    return keys["generation"].to_numpy() == first
