"""Landscape records: the one-row-per-morphology Parquet table, its chunk files and manifest.

A landscape directory holds ``manifest.json`` (how the rows were made) and chunk files
``part-<lo>-<hi>.parquet``, each holding rows ``lo..hi-1`` (positions in the run's sorted
id selection), written atomically. Columns:

=======================  ==================  ==============================================
column                   type                meaning
=======================  ==================  ==============================================
morphology_id            int64               base-5 row-major id (voxtaichi.morphology)
grid                     string              e.g. "3x3"
n_active                 int64               actuator voxels (codes 3, 4)
n_passive                int64               passive voxels (codes 1, 2)
best_fitness             float64             fitness of the best controller, as evaluated
fitness_per_generation   list<float32>       best fitness after each generation
seed                     int64 (nullable)    run seed; null for imported data
best_weights             list<float64>       optional: the best controller's flat weights
updated_fitness          float64             optional: the paper's updated estimate
=======================  ==================  ==============================================

This module needs only pyarrow, numpy and pandas, so ``analysis`` can import it.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from evo import store
from evo.store import locking

FORMAT = "voxtaichi-landscape"
FORMAT_VERSION = 1
MANIFEST = store.MANIFEST
CHUNK_PREFIX = "part"
_BATCH_CHECKPOINT = re.compile(r"^checkpoint-(\d{9})-(\d{9})\.npz$")
TRAJECTORY = "fitness_per_generation"
WEIGHTS = "best_weights"
UPDATED = "updated_fitness"

REQUIRED_COLUMNS = {
    "morphology_id": pa.int64(),
    "grid": pa.string(),
    "n_active": pa.int64(),
    "n_passive": pa.int64(),
    "best_fitness": pa.float64(),
    TRAJECTORY: pa.list_(pa.float32()),
    "seed": pa.int64(),
}
OPTIONAL_COLUMNS = {WEIGHTS: pa.list_(pa.float64()), UPDATED: pa.float64()}
MANIFEST_FIELDS = {"kind": str, "n_morphologies": int, "config": (dict, None), "grid": (str, None)}
CHUNK_HINT = ("move it aside and rerun the sweep: it recomputes exactly this chunk's rows (an "
              "imported landscape: import it again)")
_CHECKED = ["morphology_id", "grid", "seed"]  # read with any column selection, to check rows

class LandscapeFileError(store.RecordFileError):
    """A landscape directory or file is missing, corrupt or not in this format; names the file."""


def landscape_schema(with_weights: bool = False, with_updated: bool = False) -> pa.Schema:
    """Schema of a landscape table (required columns, then the optional ones asked for)."""
    fields = [pa.field(k, v) for k, v in REQUIRED_COLUMNS.items()]
    if with_weights:
        fields.append(pa.field(WEIGHTS, OPTIONAL_COLUMNS[WEIGHTS]))
    if with_updated:
        fields.append(pa.field(UPDATED, OPTIONAL_COLUMNS[UPDATED]))
    return pa.schema(fields)


def landscape_table(*, morphology_ids, grid: str, n_active, n_passive, best_fitness,
                    fitness_per_generation, seed: int | None, best_weights=None,
                    updated_fitness=None) -> pa.Table:
    """Builds a landscape table.

    Args:
        morphology_ids: int (n,).
        grid: grid text, e.g. "3x3", repeated on every row.
        n_active, n_passive: int (n,).
        best_fitness: float64 (n,).
        fitness_per_generation: float (n, generations), stored as float32.
        seed: run seed, or None (null) for imported data.
        best_weights: optional float64 (n, W).
        updated_fitness: optional float64 (n,).

    Returns:
        A pyarrow Table with ``landscape_schema`` (plus the optional columns given).
    """
    ids = np.asarray(morphology_ids, np.int64)
    n = len(ids)
    columns = {
        "morphology_id": pa.array(ids),
        "grid": pa.array([grid] * n, pa.string()),
        "n_active": pa.array(np.asarray(n_active, np.int64)),
        "n_passive": pa.array(np.asarray(n_passive, np.int64)),
        "best_fitness": pa.array(np.asarray(best_fitness, np.float64)),
        TRAJECTORY: store.list_column(fitness_per_generation, n, pa.float32()),
        "seed": pa.array([seed] * n, pa.int64()),
    }
    if best_weights is not None:
        columns[WEIGHTS] = store.list_column(best_weights, n, pa.float64())
    if updated_fitness is not None:
        columns[UPDATED] = pa.array(np.asarray(updated_fitness, np.float64))
    return pa.table(columns, schema=landscape_schema(best_weights is not None,
                                                      updated_fitness is not None))


def chunk_name(lo: int, hi: int) -> str:
    """File name of the chunk holding selection positions lo..hi-1."""
    return store.range_chunk_name(CHUNK_PREFIX, lo, hi)


def batch_checkpoint_name(lo: int, hi: int) -> str:
    """File name of the trainer checkpoint of the running batch at positions lo..hi-1."""
    return f"checkpoint-{int(lo):09d}-{int(hi):09d}.npz"


def batch_checkpoints(directory) -> list[tuple[int, int, Path]]:
    """The running batches' trainer checkpoints of a sweep directory as (lo, hi, path), by name."""
    found = []
    for path in sorted(Path(directory).iterdir()):
        match = _BATCH_CHECKPOINT.match(path.name)
        if match:
            found.append((int(match[1]), int(match[2]), path))
    return found


def chunk_files(directory) -> list[tuple[int, int, Path]]:
    """Finished chunk files of a directory as (lo, hi, path), sorted by lo.

    Raises:
        LandscapeFileError: if two chunks overlap or a name has hi <= lo.
    """
    return store.range_chunks(directory, CHUNK_PREFIX, LandscapeFileError)


remove_partial_files = store.remove_partial_files
write_table_atomic = store.write_table_atomic


def write_manifest(directory, manifest: dict) -> None:
    """Writes ``manifest.json`` atomically; adds the format name and version."""
    store.write_manifest(directory, manifest, format=FORMAT, version=FORMAT_VERSION)


def read_manifest(directory) -> dict | None:
    """The manifest of a directory, or None when there is none.

    Raises:
        LandscapeFileError: if it is not valid JSON or not this format's manifest.
    """
    return store.read_manifest(directory, format=FORMAT, version=FORMAT_VERSION,
                               error=LandscapeFileError, fields=MANIFEST_FIELDS)


def check_chunk(path) -> pa.Schema:
    """Reads a chunk's footer and checks its columns and types.

    Returns:
        The file's schema.

    Raises:
        LandscapeFileError: naming the file, if it is not Parquet or lacks a column.
    """
    return store.check_schema(path, REQUIRED_COLUMNS, OPTIONAL_COLUMNS, what="landscape chunk",
                              error=LandscapeFileError, hint=CHUNK_HINT)


def check_rows(path, table: pa.Table) -> None:
    """Checks the values of landscape rows (any selection of columns, plus ``_CHECKED``).

    Sorted unique ids valid for the one grid, counts that fit it, one seed, equal-length
    trajectories and weights, no nulls, no infinities, and NaN only in imported rows
    (seed null: the paper's files may hold failed runs); a sweep never writes NaN.

    Raises:
        LandscapeFileError: naming the file and the first bad value.
    """
    imported = len(table) and table["seed"].null_count == len(table)
    store.check_values(path, table, LandscapeFileError, CHUNK_HINT, keys=["morphology_id"],
                       minimum={"morphology_id": 0, "n_active": 0, "n_passive": 0},
                       finite=["best_fitness", TRAJECTORY, WEIGHTS, UPDATED],
                       nan_ok=["best_fitness", TRAJECTORY, UPDATED] if imported else [],
                       nullable=["seed"], one_value=["grid", "seed"],
                       equal_lengths=[TRAJECTORY, WEIGHTS])
    bounds = store.chunk_range(path, CHUNK_PREFIX)
    if bounds and len(table) != bounds[1] - bounds[0]:
        raise LandscapeFileError(f"{path}: holds {len(table)} rows, its name says "
                                 f"{bounds[1] - bounds[0]}; {CHUNK_HINT}")
    if not len(table):
        return
    grid = str(table["grid"][0])
    match = re.fullmatch(r"([1-9]\d?)x([1-9]\d?)", grid)
    if match is None:
        raise LandscapeFileError(f"{path}: grid {grid!r} is not ROWSxCOLS; {CHUNK_HINT}")
    n_cells = int(match[1]) * int(match[2])
    if table["morphology_id"][-1].as_py() >= 5 ** n_cells:
        raise LandscapeFileError(f"{path}: morphology id {table['morphology_id'][-1]} is beyond "
                                 f"the {grid} ids; {CHUNK_HINT}")
    if "n_active" in table.column_names and "n_passive" in table.column_names:
        voxels = table["n_active"].to_numpy() + table["n_passive"].to_numpy()
        if voxels.max() > n_cells:
            raise LandscapeFileError(f"{path}: a row counts {voxels.max()} voxels, more than a "
                                     f"{grid} body holds; {CHUNK_HINT}")


def read_chunks(paths, columns) -> pa.Table:
    """``columns`` of chunk files, each file's rows checked (``check_rows``), concatenated.

    Raises:
        LandscapeFileError: naming the first unreadable or bad file.
    """
    for path in paths:
        check_chunk(path)
    extra = [c for c in _CHECKED if c not in columns]
    table = store.read_tables(paths, [*columns, *extra], LandscapeFileError, check=check_rows,
                              hint=CHUNK_HINT)
    return table.drop_columns(extra)


def column_names(directory) -> list[str]:
    """The columns a landscape directory's chunks hold ([] if it has none or is no directory).

    Raises:
        LandscapeFileError: if its first chunk is not a landscape chunk.
    """
    chunks = chunk_files(directory) if Path(directory).is_dir() else []
    return check_chunk(chunks[0][2]).names if chunks else []


def read_column(path, name: str) -> np.ndarray:
    """One scalar column of a chunk file as a NumPy array (the file's rows checked).

    Raises:
        LandscapeFileError: if the file is unreadable, lacks the column or holds bad rows.
    """
    return read_chunks([path], [name])[name].to_numpy()


def read_controller(directory, morphology_id: int) -> tuple[str, np.ndarray]:
    """One morphology's stored best controller; reads the weights of the one chunk holding it.

    Returns:
        (grid text, e.g. "3x3"; flat weights float64 [W]).

    Raises:
        LandscapeFileError: no such morphology, or the sweep stored no controllers
            (run it with save_controllers / --save-controllers).
    """
    frame = load_landscape(directory, columns=["morphology_id", "grid"])
    hit = np.flatnonzero(frame["morphology_id"].to_numpy() == morphology_id)
    if not hit.size:
        raise LandscapeFileError(f"{directory}: no morphology {morphology_id} in this landscape")
    grid = str(frame["grid"].iloc[int(hit[0])])
    for _, _, path in chunk_files(directory):
        rows = np.flatnonzero(read_column(path, "morphology_id") == morphology_id)
        if rows.size:
            if WEIGHTS not in check_chunk(path).names:
                raise LandscapeFileError(f"{directory}: no controller weights stored (run the "
                                         "sweep with --save-controllers)")
            value = read_chunks([path], [WEIGHTS])[WEIGHTS][int(rows[0])].as_py()
            return grid, np.asarray(value, dtype=np.float64)
    raise LandscapeFileError(f"{directory}: no chunk file holds morphology {morphology_id}")


def best_morphologies(directory, n: int, by: str = "best_fitness") -> pd.DataFrame:
    """The `n` fittest morphologies of a landscape by column `by` (ties keep id order, NaN last).

    Returns:
        DataFrame with columns morphology_id, grid, best_fitness (and `by`), best first.
    """
    columns = list(dict.fromkeys(["morphology_id", "grid", "best_fitness", by]))
    frame = load_landscape(directory, columns=columns)
    return frame.sort_values(by, ascending=False, kind="stable", na_position="last").head(n)


_BOOKKEEPING = {MANIFEST, *locking.FILES}  # files that are not records


def check_output_dir(directory) -> None:
    """Refuse an output path that cannot become a landscape directory: a file, or a non-empty
    directory holding no landscape (no manifest). Nothing is created.

    Raises:
        LandscapeFileError: naming the path and why.
    """
    store.check_output_dir(directory, "landscape", LandscapeFileError, _BOOKKEEPING)


def read_landscape_table(directory, columns=None, with_weights: bool = False) -> pa.Table:
    """Reads every chunk of a landscape directory into one Arrow table sorted by morphology_id.

    Args:
        directory: the landscape directory.
        columns: names to read (default: all but best_weights).
        with_weights: also read best_weights when columns is None.

    Raises:
        LandscapeFileError: if the directory has no manifest or chunks, or a file is
            corrupt, foreign, or disagrees with the others' columns.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise LandscapeFileError(f"{directory}: no such landscape directory")
    read_manifest(directory)
    chunks = chunk_files(directory)
    if not chunks:
        raise LandscapeFileError(f"{directory}: no landscape chunk files (part-*.parquet)")
    paths = [path for _, _, path in chunks]
    names = store.check_chunks(paths, REQUIRED_COLUMNS, OPTIONAL_COLUMNS, what="landscape chunk",
                               error=LandscapeFileError, hint=CHUNK_HINT)
    if columns is None:
        columns = [n for n in names if n != WEIGHTS or with_weights]
    missing = [c for c in columns if c not in names]
    if missing:
        raise LandscapeFileError(f"{directory}: no column(s) {missing}; has {sorted(names)}")
    table = read_chunks(paths, list(dict.fromkeys([*columns, *_CHECKED])))
    ids = table["morphology_id"].to_numpy()
    if len(ids) > 1 and not np.all(ids[1:] > ids[:-1]):  # chunks of one run are already sorted
        table = table.sort_by("morphology_id")
    store.check_values(directory, table, LandscapeFileError,
                       "the chunks are of different runs: move the foreign ones aside",
                       keys=["morphology_id"], nullable=["seed"], one_value=["grid", "seed"],
                       equal_lengths=[TRAJECTORY, WEIGHTS])
    return table.select(columns)


def load_landscape(directory, columns=None, with_weights: bool = False) -> pd.DataFrame:
    """Loads a landscape directory as a DataFrame, one row per morphology, sorted by id.

    Scalar columns are NumPy-backed; list columns (fitness_per_generation, best_weights)
    stay Arrow-backed (``pd.ArrowDtype``) so loading is zero-copy; ``fitness_matrix``
    turns one into a dense array.

    Args:
        directory: the landscape directory.
        columns: names to read (default: all but best_weights; reading only scalar columns
            is much faster).
        with_weights: also read best_weights when columns is None.

    Raises:
        LandscapeFileError: as for ``read_landscape_table``.
    """
    table = read_landscape_table(directory, columns, with_weights)
    return table.to_pandas(types_mapper=lambda t: pd.ArrowDtype(t) if pa.types.is_list(t) else None)


def fitness_matrix(frame: pd.DataFrame, column: str = TRAJECTORY) -> np.ndarray:
    """A list column of equal-length rows as a dense (n, k) array (float32 for trajectories).

    Raises:
        ValueError: if rows differ in length or contain nulls.
    """
    series = frame[column]
    arrow = isinstance(series.dtype, pd.ArrowDtype)
    array = pa.array(series.array) if arrow else pa.array(series.tolist())
    if isinstance(array, pa.ChunkedArray):
        array = array.combine_chunks()
    lengths = np.asarray(array.value_lengths().fill_null(-1))
    if len(lengths) and (lengths.min() != lengths.max() or lengths.min() < 0):
        raise ValueError(f"column {column!r} rows differ in length or are null")
    values = array.flatten().to_numpy(zero_copy_only=False)
    return values.reshape(len(array), lengths[0] if len(lengths) else 0)
