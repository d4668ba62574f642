"""A landscape as the analyses see it, and the landscape update (T: each body's best known fitness).

T(body), "the landscape's fitness", is the *updated* landscape: each body's swept
``best_fitness`` raised to the best fitness any co-optimization run observed for it
(the paper's update of 94,201 bodies). A landscape that already is an updated one (written by
``write_updated_landscape``, or imported with the paper's ``updated_results.pkl``) carries T in
its ``updated_fitness`` column and is used as it is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from evo.coopt.algorithms import CO_OPTIMIZERS
from evo.landscape import records

COOPTIMIZERS = CO_OPTIMIZERS
"""Algorithms whose observed fitness updates the landscape (not the two treatments)."""

UPDATE_COLUMNS = ("update_algorithm", "update_run", "update_source")
MEASURES = {"robust": "by its median under perturbations", "screen": "by its best open-loop gait"}
_SCALARS = ["morphology_id", "grid", "n_active", "n_passive", "best_fitness"]


@dataclass
class Landscape:
    """One row per body, sorted by id.

    Attributes:
        ids: int64 (N,) morphology ids, ascending.
        grid: e.g. "3x3".
        initial: float64 (N,) swept ``best_fitness``.
        n_active, n_passive: int64 (N,) voxel counts.
        updated: float64 (N,) T when the landscape is an updated one, else None.
        manifest: the directory's manifest ({} for in-memory landscapes).
        directory: where it was read from, or None.
        trajectories: float32 (N, G) fitness per generation, if loaded or given.
    """

    ids: np.ndarray
    grid: str
    initial: np.ndarray
    n_active: np.ndarray
    n_passive: np.ndarray
    updated: np.ndarray | None = None
    manifest: dict = field(default_factory=dict)
    directory: Path | None = None
    trajectories: np.ndarray | None = None
    update_algorithm: np.ndarray | None = None

    @classmethod
    def from_frame(cls, frame: pd.DataFrame, manifest: dict | None = None, directory=None) -> "Landscape":
        """From a ``evo.landscape.records.load_landscape`` frame (trajectories kept if the column is there)."""
        frame = frame.sort_values("morphology_id", kind="stable")
        grids = frame["grid"].unique()
        if len(grids) != 1:
            raise ValueError(f"a landscape holds one grid, this one has {list(grids)}")
        updated = None
        if records.UPDATED in frame:
            updated = frame[records.UPDATED].to_numpy(np.float64)
        trajectories = records.fitness_matrix(frame) if records.TRAJECTORY in frame else None
        algorithm = frame["update_algorithm"].to_numpy(object) if "update_algorithm" in frame else None
        return cls(ids=frame["morphology_id"].to_numpy(np.int64), grid=str(grids[0]),
                   initial=frame["best_fitness"].to_numpy(np.float64),
                   n_active=frame["n_active"].to_numpy(np.int64),
                   n_passive=frame["n_passive"].to_numpy(np.int64), updated=updated,
                   manifest=dict(manifest or {}), directory=None if directory is None else Path(directory),
                   trajectories=trajectories, update_algorithm=algorithm)

    @property
    def is_updated(self) -> bool:
        return self.updated is not None

    @property
    def measure(self) -> str:
        """What its ``initial`` values are, in the analyses' words: "as swept", or the median
        of a robust landscape (`landscape robust`), or a gait screen's value."""
        return MEASURES.get(self.manifest.get("kind"), "as swept")

    def __len__(self) -> int:
        return len(self.ids)

    def index_of(self, body_ids) -> np.ndarray:
        """Row positions int64 of morphology ids.

        Raises:
            ValueError: naming how many ids (and some of them) the landscape lacks.
        """
        body_ids = np.asarray(body_ids, np.int64).reshape(-1)
        pos = np.minimum(np.searchsorted(self.ids, body_ids), max(len(self.ids) - 1, 0))
        missing = self.ids[pos] != body_ids if len(self.ids) else np.ones(len(body_ids), bool)
        if missing.any():
            bad = np.unique(body_ids[missing])
            raise ValueError(f"the landscape ({self.grid}, {len(self.ids):,} bodies) lacks {len(bad):,} "
                             f"bodies the records use, e.g. {bad[:5].tolist()}")
        return pos

    @property
    def task(self) -> dict:
        """The task its fitness values were measured on ({"name", "version"}; an update's is
        its source's; Walker-v0 for records from before tasks were recorded)."""
        from evo.evaluators import stored_task

        source = (self.manifest.get("source") or {}).get("manifest") or {}
        return stored_task(self.manifest if "task" in self.manifest else source)

    def load_trajectories(self) -> np.ndarray:
        """float32 (N, G) fitness per generation (read from the directory once)."""
        if self.trajectories is None:
            if self.directory is None:
                raise ValueError("this landscape has no fitness trajectories")
            frame = records.load_landscape(self.directory, columns=["morphology_id", records.TRAJECTORY])
            if not np.array_equal(frame["morphology_id"].to_numpy(np.int64), self.ids):
                raise ValueError(f"{self.directory}: trajectory rows differ from the scalar rows")
            self.trajectories = records.fitness_matrix(frame)
        return self.trajectories


def top_positions(landscape: Landscape, fitness: np.ndarray, n: int) -> np.ndarray:
    """Row positions of the n fittest bodies by ``fitness`` (e.g. T), best first; ties keep id
    order and NaN ranks last."""
    return np.lexsort((landscape.ids, -np.where(np.isnan(fitness), -np.inf, fitness)))[:n]


def load(directory) -> Landscape:
    """Reads a landscape directory's scalar columns (trajectories are read on demand).

    Raises:
        evo.landscape.records.LandscapeFileError: if the directory is not a readable landscape.
    """
    names = records.column_names(directory)
    columns = _SCALARS + [c for c in (records.UPDATED, *UPDATE_COLUMNS) if c in names]
    frame = records.load_landscape(directory, columns=columns)
    return Landscape.from_frame(frame, records.read_manifest(directory) or {}, directory)


SCREEN_COLUMNS = ("task", "morphology_id", "fitness")
"""What a gait screen's CSV holds (`cli.py screen --out`, `benchmarks.screen_tasks --out`)."""


def load_screen(path, grid: str, task: str, column: str = "fitness") -> Landscape:
    """A gait screen's CSV as a landscape of one task: each body's best open-loop gait as its
    fitness, to set a trained landscape against a controller without training (`analyze compare`).

    Args:
        path: the CSV; its rows of other tasks are left out.
        grid: the bodies' grid (the CSV's ids are read in it).
        task: the task whose rows are read, by EvoGym's name.
        column: the value read as the body's fitness: "fitness" (the best gait's), or
            "robust_fitness" (its median under perturbations, `screen --perturbations N`).

    Raises:
        ValueError: if the file lacks a column of ``SCREEN_COLUMNS`` or ``column``, has no row
            of the task, or names a body twice or one that is not viable.
    """
    from voxtaichi.morphology import bodies_from_ids, count_materials, is_viable

    try:
        frame = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not a readable gait screen ({err})") from None
    missing = [c for c in SCREEN_COLUMNS if c not in frame]
    if missing:
        raise ValueError(f"{path}: a gait screen needs columns {list(SCREEN_COLUMNS)}, this one "
                         f"lacks {missing} (`cli.py screen --out` writes them)")
    if column not in frame:
        raise ValueError(f"{path}: no {column} column (`cli.py screen --perturbations N` writes it)")
    rows = frame[frame["task"] == task]
    if rows.empty:
        raise ValueError(f"{path}: no screened body of {task} (it holds "
                         f"{sorted(frame['task'].unique())})")
    for name, kind in (("morphology_id", "i"), (column, "f")):
        if rows[name].dtype.kind not in ("i" + kind):
            raise ValueError(f"{path}: {name} holds values that are not numbers, e.g. "
                             f"{rows[name].iloc[0]!r}")
    ids = rows["morphology_id"].to_numpy(np.int64)
    if len(np.unique(ids)) != len(ids):
        raise ValueError(f"{path}: {task} screens some bodies twice")
    bodies = bodies_from_ids(ids, grid)
    if not is_viable(bodies).all():
        raise ValueError(f"{path}: ids that are not viable {grid} bodies, e.g. "
                         f"{ids[~is_viable(bodies)][:5].tolist()}")
    counts = count_materials(bodies)
    table = pd.DataFrame({"morphology_id": ids, "grid": grid, "n_active": counts["n_active"],
                          "n_passive": counts["n_passive"],
                          "best_fitness": rows[column].to_numpy(np.float64)})
    return Landscape.from_frame(table, {"kind": "screen", "column": column, "task": {"name": task}})


@dataclass
class Update:
    """The landscape update: T and where each value came from.

    Attributes:
        fitness: float64 (N,) T in landscape order.
        algorithm: object (N,) the algorithm that raised each body ("initial" if none).
        run: int64 (N,) that run's index (-1 if none).
        source: int64 (N,) index of its records directory in the inputs (-1 if none or
            unknown).
        raised: bool (N,) whether a run raised the body above its swept value.
    """

    fitness: np.ndarray
    algorithm: np.ndarray
    run: np.ndarray
    source: np.ndarray
    raised: np.ndarray

    def counts(self) -> dict:
        """{"n_updated", "n_updated_by_algorithm"}: bodies whose value a run raised."""
        algos, n = np.unique(self.algorithm[self.raised].astype(str), return_counts=True)
        return {"n_updated": int(self.raised.sum()),
                "n_updated_by_algorithm": {str(a): int(k) for a, k in zip(algos, n)}}


def compute_update(landscape: Landscape, body_best: pd.DataFrame | None) -> Update:
    """T = max(swept best_fitness, best fitness any co-optimizer run observed for the body).

    Args:
        landscape: the swept landscape (its ``initial`` values are the base).
        body_best: rows (algorithm, source, run, body_id, best_fitness) of every run; rows of
            algorithms outside ``COOPTIMIZERS`` are ignored. None: nothing observed.

    Returns:
        The update; a body keeps its initial value (source -1) unless a run observed a
        strictly higher one. Ties between runs go to the first (source, run) in order.

    Raises:
        ValueError: if a run observed a body the landscape lacks.
    """
    n = len(landscape)
    fitness = landscape.initial.copy()
    algorithm = np.full(n, "initial", object)
    run, source = np.full(n, -1, np.int64), np.full(n, -1, np.int64)
    if body_best is not None and len(body_best):
        rows = body_best[body_best["algorithm"].isin(COOPTIMIZERS)]
        rows = rows[np.isfinite(rows["best_fitness"].to_numpy(np.float64))]
        if len(rows):
            rows = rows.sort_values(["best_fitness", "source", "run"], ascending=[False, True, True],
                                    kind="stable").drop_duplicates("body_id")
            pos = landscape.index_of(rows["body_id"].to_numpy(np.int64))
            value = rows["best_fitness"].to_numpy(np.float64)
            base = np.where(np.isnan(fitness[pos]), -np.inf, fitness[pos])
            up = value > base
            pos = pos[up]
            fitness[pos] = value[up]
            algorithm[pos] = rows["algorithm"].to_numpy(object)[up]
            run[pos] = rows["run"].to_numpy(np.int64)[up]
            source[pos] = rows["source"].to_numpy(np.int64)[up]
    return Update(fitness, algorithm, run, source, source >= 0)


def stored_update(landscape: Landscape) -> Update:
    """The update an updated landscape carries: T is its ``updated_fitness``; a body counts as
    raised where T exceeds the swept value, and its algorithm is the ``update_algorithm``
    column when ``write_updated_landscape`` wrote one ("unknown" otherwise, e.g. for the
    paper's imported values). Run and source indices are not carried over (-1)."""
    if not landscape.is_updated:
        raise ValueError("the landscape is not an updated one")
    n = len(landscape)
    raised = landscape.updated > np.where(np.isnan(landscape.initial), -np.inf, landscape.initial)
    algorithm = (landscape.update_algorithm.astype(object) if landscape.update_algorithm is not None
                 else np.where(raised, "unknown", "initial").astype(object))
    none = np.full(n, -1, np.int64)
    return Update(landscape.updated.copy(), algorithm, none, none.copy(), raised)


def true_fitness(landscape: Landscape, body_best: pd.DataFrame | None) -> Update:
    """The update that defines T: the landscape's own if it is an updated one (``--runs`` are
    then not used for T), else ``compute_update`` from the runs' best fitness per body."""
    return stored_update(landscape) if landscape.is_updated else compute_update(landscape, body_best)


def write_updated_landscape(landscape: Landscape, update: Update, out_dir, run_dirs=()) -> dict:
    """Writes a new landscape directory: the source's rows (trajectories included) plus
    ``updated_fitness`` (T) and where it came from (``update_algorithm``: "initial" or the
    algorithm; ``update_run``, ``update_source``: index into the manifest's ``source.runs``;
    -1 when unchanged). Chunk by chunk, so memory stays at one chunk.

    Returns:
        The new manifest (kind "update", ``updated: true``, counts per algorithm).

    Raises:
        LandscapeFileError: if out_dir is not empty or the source is already updated.
    """
    if landscape.directory is None:
        raise ValueError("the landscape to update must be a directory")
    if landscape.is_updated:
        raise records.LandscapeFileError(f"{landscape.directory}: already an updated landscape")
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise records.LandscapeFileError(f"{out_dir}: not empty; write the update into a new directory")
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = {"kind": "update", "updated": True, "grid": landscape.grid, "task": landscape.task,
                "n_morphologies": len(landscape), **update.counts(),
                "source": {"landscape": str(landscape.directory), "manifest": landscape.manifest,
                           "runs": [str(d) for d in run_dirs],
                           "rule": "max(best_fitness, best fitness observed by any afpo, map-elites "
                                   "or mip run)"}}
    records.write_manifest(out_dir, manifest)
    for lo, hi, path in records.chunk_files(landscape.directory):
        table = records.read_chunks([path], records.check_chunk(path).names)
        table = table.drop_columns([c for c in (records.UPDATED, *UPDATE_COLUMNS) if c in table.column_names])
        pos = landscape.index_of(table["morphology_id"].to_numpy())
        table = (table.append_column(records.UPDATED, pa.array(update.fitness[pos], pa.float64()))
                 .append_column("update_algorithm", pa.array(update.algorithm[pos].astype(str), pa.string()))
                 .append_column("update_run", pa.array(update.run[pos], pa.int64()))
                 .append_column("update_source", pa.array(update.source[pos], pa.int64())))
        records.write_table_atomic(table, out_dir / records.chunk_name(lo, hi))
    return manifest
