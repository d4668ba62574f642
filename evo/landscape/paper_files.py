"""Import and export of the paper's published landscape files, as landscape directories.

The paper's data (mertan-a/morphology-fitness-landscape, results/compressed_data.tar.gz):

* ``raw_results.npy``: ``np.save`` of a dict {morphology id: 300 per-generation best
  fitnesses} (1-D float64 arrays or lists).
* ``updated_results.pkl``: a pickled dict {morphology id: float}, the updated estimate.

Both are pickles. They are read with ``evo.store.safe_pickle``, which admits only plain data and
refuses, unrun, a file that names anything else. Imported rows get
``best_fitness = max(trajectory)`` (NaN ignored), the trajectory as float32, a null ``seed``
and, when given, ``updated_fitness``. Export writes float64 arrays, so a trajectory
survives import -> export rounded to float32, while best_fitness and updated_fitness
survive exactly.
"""

from __future__ import annotations

import dataclasses
import pickle
import warnings
from pathlib import Path

import numpy as np

from evo import store
from evo.landscape import records
from evo.mlp import grid_name
from evo.store import safe_pickle
from voxtaichi.morphology import bodies_from_ids, count_materials, is_viable

_BLOCK = 65536  # rows converted at a time, bounding float64 temporaries


class MalformedFileError(records.LandscapeFileError):
    """A published-format file does not hold what the format says; the message says why."""


@dataclasses.dataclass(frozen=True)
class PublishedLandscape:
    """The content of the paper's files, sorted by id.

    Attributes:
        morphology_ids: int64 (n,).
        trajectories: float32 (n, generations).
        best_fitness: float64 (n,), the trajectory maxima taken in float64.
        updated_fitness: float64 (n,) or None.
    """

    morphology_ids: np.ndarray
    trajectories: np.ndarray
    best_fitness: np.ndarray
    updated_fitness: np.ndarray | None = None


def _is_id(key) -> bool:
    return isinstance(key, (int, np.integer)) and not isinstance(key, (bool, np.bool_)) and key >= 0


def _load_pickled_dict(path: Path, what: str) -> dict:
    path = Path(path)
    try:
        obj = safe_pickle.load(path)
    except safe_pickle.UnsafePickleError as e:
        raise MalformedFileError(f"{path}: {e}; not loaded") from None
    except FileNotFoundError:
        raise MalformedFileError(f"{path}: no such file") from None
    except Exception as e:  # pickle and np.load raise many types on garbage input
        raise MalformedFileError(f"{path}: not a readable {what} file "
                                 f"({type(e).__name__}: {store.short(e)}); give the paper's "
                                 f"{what} file as published") from None
    if not isinstance(obj, dict):
        raise MalformedFileError(f"{path}: expected a pickled dict {{morphology id: ...}} ({what}), "
                                 f"got {type(obj).__name__}")
    if not obj:
        raise MalformedFileError(f"{path}: the dict is empty")
    bad = next((k for k in obj if not _is_id(k)), None)
    if bad is not None:
        raise MalformedFileError(f"{path}: keys must be non-negative integer morphology ids, "
                                 f"found {bad!r} ({type(bad).__name__})")
    return obj


def _as_trajectory(value) -> np.ndarray | None:
    """value as a 1-D float64 array, or None when it is not a 1-D sequence of numbers."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (ValueError, TypeError):
        return None
    return array if array.ndim == 1 else None


def _trajectory_block(path: Path, keys: list, values: list, n_gen: int | None) -> np.ndarray:
    """Stacks values into float64 (len(values), G); raises MalformedFileError naming a bad id."""
    arrays = [_as_trajectory(v) for v in values]
    n_gen = n_gen if n_gen is not None else (len(arrays[0]) if arrays[0] is not None else None)
    for key, value, array in zip(keys, values, arrays):
        if array is None or len(array) != n_gen or n_gen == 0:
            raise MalformedFileError(
                f"{path}: each value must be a non-empty 1-D sequence of numbers, all of one length "
                f"(per-generation fitnesses); id {key} has {type(value).__name__} {value!r:.60}"
                + ("" if array is None or n_gen is None
                   else f" of length {len(array)}, expected {n_gen}"))
    return np.stack(arrays)


def read_raw_results(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reads ``raw_results.npy``.

    Returns:
        (ids int64 (n,), trajectories float32 (n, G), best float64 (n,)), sorted by id.

    Raises:
        MalformedFileError: if the file is unreadable, not a dict of ids, or the values are
            not equal-length 1-D numeric sequences.
    """
    path = Path(path)
    raw = _load_pickled_dict(path, "raw_results")
    ids = np.fromiter(raw.keys(), np.int64, len(raw))
    order = np.argsort(ids, kind="stable")
    keys = [int(k) for k in ids[order]]
    values = list(raw.values())
    values = [values[i] for i in order]
    n_gen, trajectories, best = None, None, np.empty(len(keys))
    for start in range(0, len(keys), _BLOCK):
        block = _trajectory_block(path, keys[start:start + _BLOCK], values[start:start + _BLOCK], n_gen)
        if trajectories is None:
            n_gen = block.shape[1]
            trajectories = np.empty((len(keys), n_gen), np.float32)
        trajectories[start:start + len(block)] = block
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows stay NaN
            best[start:start + len(block)] = np.nanmax(block, axis=1)
    return np.asarray(keys, np.int64), trajectories, best


def read_updated_results(path, ids: np.ndarray) -> np.ndarray:
    """Reads ``updated_results.pkl`` for the given ids.

    Args:
        path: the pickle.
        ids: int64 (n,), the raw file's ids; the pickle must hold exactly these.

    Returns:
        float64 (n,), aligned with ids.

    Raises:
        MalformedFileError: if unreadable, not a dict of ids to numbers, or its ids differ.
    """
    path = Path(path)
    updated = _load_pickled_dict(path, "updated_results")
    numbers = (int, float, np.integer, np.floating)
    bad = next((k for k, v in updated.items()
                if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers)), None)
    if bad is not None:
        raise MalformedFileError(f"{path}: values must be numbers (fitness); id {bad} has "
                                 f"{updated[bad]!r:.80} ({type(updated[bad]).__name__})")
    keys = np.fromiter(updated.keys(), np.int64, len(updated))
    if len(keys) != len(ids) or not np.array_equal(np.sort(keys), ids):
        extra, missing = np.setdiff1d(keys, ids), np.setdiff1d(ids, keys)
        raise MalformedFileError(f"{path}: its ids differ from the raw results' ({len(extra)} "
                                 f"extra, e.g. {extra[:3].tolist()}; {len(missing)} missing, "
                                 f"e.g. {missing[:3].tolist()})")
    return np.array([float(updated[int(i)]) for i in ids], np.float64)


def read_published(raw_path, updated_path=None) -> PublishedLandscape:
    """Reads the paper's files (see ``read_raw_results`` and ``read_updated_results``)."""
    ids, trajectories, best = read_raw_results(raw_path)
    updated = None if updated_path is None else read_updated_results(updated_path, ids)
    return PublishedLandscape(ids, trajectories, best, updated)


def import_landscape(raw_path, out_dir, updated_path=None, grid="3x3",
                     chunk_size: int = 100_000) -> int:
    """Imports the paper's files into a new landscape directory (``evo.landscape.records`` layout).

    Args:
        raw_path: ``raw_results.npy``.
        out_dir: new or empty directory.
        updated_path: optional ``updated_results.pkl`` (adds ``updated_fitness``).
        grid: the ids' grid ("3x3" for the paper).
        chunk_size: rows per chunk file.

    Returns:
        Rows imported.

    Raises:
        MalformedFileError: on malformed input files or ids that are not viable bodies.
        LandscapeFileError: if out_dir already holds files.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        stored = records.read_manifest(out_dir) if (out_dir / records.MANIFEST).exists() else None
        holds = f"holds a {stored.get('kind')} landscape" if isinstance(stored, dict) else "is not empty"
        raise records.LandscapeFileError(f"{out_dir} {holds}; imported values never mix with "
                                         "other records: import into a new directory")
    data = read_published(raw_path, updated_path)
    grid = grid_name(grid)
    try:
        bodies = bodies_from_ids(data.morphology_ids, grid)
    except ValueError as e:
        raise MalformedFileError(f"{raw_path}: {e}") from None
    viable = is_viable(bodies)
    if not viable.all():
        raise MalformedFileError(f"{raw_path}: ids that are not viable {grid} bodies, e.g. "
                                 f"{data.morphology_ids[~viable][:5].tolist()}")
    counts = count_materials(bodies)
    out_dir.mkdir(parents=True, exist_ok=True)
    records.write_manifest(out_dir, {
        "kind": "import", "grid": grid, "n_morphologies": len(data.morphology_ids),
        "generations": int(data.trajectories.shape[1]),
        "source": {"raw_results": Path(raw_path).name,
                   "updated_results": None if updated_path is None else Path(updated_path).name}})
    for lo in range(0, len(data.morphology_ids), chunk_size):
        hi = min(lo + chunk_size, len(data.morphology_ids))
        table = records.landscape_table(
            morphology_ids=data.morphology_ids[lo:hi], grid=grid,
            n_active=counts["n_active"][lo:hi], n_passive=counts["n_passive"][lo:hi],
            best_fitness=data.best_fitness[lo:hi], fitness_per_generation=data.trajectories[lo:hi],
            seed=None,
            updated_fitness=None if data.updated_fitness is None else data.updated_fitness[lo:hi])
        records.write_table_atomic(table, out_dir / records.chunk_name(lo, hi))
    return len(data.morphology_ids)


def _atomic_pickle(obj, path: Path, save) -> None:
    tmp = path.with_name(f"{path.name}.tmp-export")
    try:
        with open(tmp, "wb") as f:
            save(f, obj)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def export_landscape(directory, raw_path, updated_path=None) -> int:
    """Writes a landscape directory in the paper's formats.

    Args:
        directory: a landscape directory (a sweep or an import).
        raw_path: where to write ``raw_results.npy`` (dict id -> float64 array of the
            per-generation trajectory).
        updated_path: optional ``updated_results.pkl`` path (dict id -> float): the
            ``updated_fitness`` column when present, else ``best_fitness``.

    Returns:
        Rows exported.

    Raises:
        LandscapeFileError: if the directory is not a readable landscape.
    """
    updated_column = (records.UPDATED if records.UPDATED in records.column_names(directory)
                      else "best_fitness")
    table = records.read_landscape_table(
        directory, columns=["morphology_id", records.TRAJECTORY, updated_column])
    ids = table["morphology_id"].to_numpy()
    trajectories = table[records.TRAJECTORY].combine_chunks()
    lengths = trajectories.value_lengths().to_numpy(zero_copy_only=False)
    flat = trajectories.flatten().to_numpy().astype(np.float64)
    bounds = np.concatenate([[0], np.cumsum(lengths)])
    raw = {int(i): flat[bounds[k]:bounds[k + 1]].copy() for k, i in enumerate(ids)}
    _atomic_pickle(raw, Path(raw_path), lambda f, obj: np.save(f, obj, allow_pickle=True))
    if updated_path is not None:
        values = table[updated_column].to_numpy()
        updated = {int(i): float(v) for i, v in zip(ids, values)}
        _atomic_pickle(updated, Path(updated_path),
                       lambda f, obj: pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL))
    return len(ids)
