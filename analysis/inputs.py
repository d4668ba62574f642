"""The one place that reads co-optimization records (``cli.py coopt`` output directories).

Everything else in ``analysis`` sees only the frames this module returns, read through
``evo.coopt.records`` (``read_coopt_manifest``, ``load_pool``, ``load_champions``,
``load_body_best``) and checked here for the columns and values the analyses rely on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
import pandas as pd
import pyarrow as pa

from evo.coopt import records as rec
from evo.coopt.algorithms import PRESENTATION_ORDER
from evo.population import MUTATIONS
from evo.store import RecordFileError

# the algorithms in the order the analyses present them (the records name them)
ALGORITHMS = PRESENTATION_ORDER


def _dtypes(schema: dict, names=None) -> dict:
    """The record schema's columns (``evo.coopt.records``) as the dtypes checked here."""
    return {n: object if t == pa.string() else np.dtype(t.to_pandas_dtype()).type
            for n, t in schema.items() if names is None or n in names}


POOL_COLUMNS = _dtypes(rec.POOL_COLUMNS)
LEARNING_COLUMNS = _dtypes(rec.LEARNING_COLUMNS)  # kept when present: runs with --learning
CHAMPION_COLUMNS = _dtypes(rec.CHAMPION_COLUMNS, ("run", "uid", "body_id", "fitness"))
BODY_BEST_COLUMNS = _dtypes(rec.BODY_BEST_COLUMNS)


def newborn(pool: pd.DataFrame) -> np.ndarray:
    """bool (len(pool),): the row is its individual's first in its run, the generation it was
    made in.

    A parent carried into later pools keeps the ``mutation`` it was born with, so "generation
    g's body-mutation offspring" are the rows of g with mutation ``body`` that are newborn;
    without this, a long-lived parent is counted again in every generation it survives.
    """
    first = pool.groupby(["run", "uid"], sort=False)["generation"].transform("min")
    return pool["generation"].to_numpy(np.int64) == first.to_numpy(np.int64)


class RecordsError(ValueError):
    """A co-optimization records directory is missing, unreadable or not in the expected form."""


# ------------------------------------------------------------------------------ the readers
def _reading(read, directory: Path):
    try:
        return read(directory)
    except RecordFileError as err:
        raise RecordsError(str(err)) from None


def _read_manifest(directory: Path) -> dict:
    return _reading(rec.read_coopt_manifest, directory)


def _read_pool(directory: Path) -> pd.DataFrame:
    return _reading(rec.load_pool, directory)


def _read_champions(directory: Path) -> pd.DataFrame:
    return _reading(rec.load_champions, directory)


def _read_body_best(directory: Path) -> pd.DataFrame:
    return _reading(rec.load_body_best, directory)


# ------------------------------------------------------------------------------ checked frames
def _checked(frame: pd.DataFrame, columns: dict, what: str) -> pd.DataFrame:
    missing = [c for c in columns if c not in frame]
    if missing:
        raise RecordsError(f"{what}: no column(s) {missing}; has {list(frame.columns)}")
    out = frame[list(columns)].copy()
    for name, dtype in columns.items():
        if dtype is object:
            out[name] = out[name].astype(str)
        else:
            try:
                out[name] = out[name].to_numpy(dtype)
            except (TypeError, ValueError) as err:
                raise RecordsError(f"{what}: column {name!r} is not {np.dtype(dtype)} ({err})") from None
    return out


def check_pool(pool: pd.DataFrame, what: str = "pool table") -> pd.DataFrame:
    """The pool columns in their types, sorted by (run, generation, slot).

    Raises:
        RecordsError: on a missing column, an unknown algorithm or mutation, or a repeated slot.
    """
    pool = _checked(pool, {**POOL_COLUMNS, **{c: d for c, d in LEARNING_COLUMNS.items() if c in pool}}, what)
    for column, known in (("algorithm", ALGORITHMS), ("mutation", MUTATIONS)):
        bad = set(pool[column].unique()) - set(known)
        if bad:
            raise RecordsError(f"{what}: unknown {column} value(s) {sorted(bad)}; expected {known}")
    pool = pool.sort_values(["run", "generation", "slot"], kind="stable", ignore_index=True)
    key = pool[["run", "generation", "slot"]].to_numpy()
    if len(key) > 1 and not np.all(np.any(key[1:] != key[:-1], axis=1)):
        raise RecordsError(f"{what}: a (run, generation, slot) occurs twice")
    return pool


@dataclass
class Source:
    """One records directory (or one in-memory set of frames): a single algorithm."""

    index: int
    algorithm: str
    manifest: dict
    directory: Path | None = None
    frames: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return str(self.directory) if self.directory is not None else f"records {self.index}"

    def _frame(self, kind: str) -> pd.DataFrame:
        if kind in self.frames:
            return self.frames[kind]
        reader = {"pool": _read_pool, "champions": _read_champions, "body_best": _read_body_best}[kind]
        return reader(self.directory)

    def pool(self) -> pd.DataFrame:
        """The checked pool table (read on each call: pools are the large tables)."""
        pool = self._frame("pool").copy()
        if "algorithm" not in pool:
            pool["algorithm"] = self.algorithm
        pool = check_pool(pool, f"{self.name}: pool table")
        if set(pool["algorithm"].unique()) - {self.algorithm}:
            raise RecordsError(f"{self.name}: pool rows of {sorted(pool['algorithm'].unique())}, "
                               f"the manifest says {self.algorithm!r}")
        return pool

    def small(self, kind: str) -> pd.DataFrame:
        columns = CHAMPION_COLUMNS if kind == "champions" else BODY_BEST_COLUMNS
        frame = _checked(self._frame(kind), columns, f"{self.name}: {kind} table")
        frame.insert(0, "source", self.index)
        frame.insert(0, "algorithm", self.algorithm)
        return frame


@dataclass
class CooptRecords:
    """The co-optimization records given to the analyses (``--runs DIR...``)."""

    sources: list[Source]
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def algorithms(self) -> list[str]:
        """Algorithms present, in ``ALGORITHMS`` order."""
        present = {s.algorithm for s in self.sources}
        return [a for a in ALGORITHMS if a in present]

    @property
    def grids(self) -> set[str]:
        return {str(s.manifest.get("config", {}).get("grid")) for s in self.sources
                if s.manifest.get("config", {}).get("grid") is not None}

    @property
    def tasks(self) -> set[str]:
        """The tasks the sources ran (Walker-v0 for records from before tasks were recorded)."""
        from evo.evaluators import stored_task

        return {stored_task(s.manifest)["name"] for s in self.sources}

    @property
    def learns(self) -> bool:
        """Whether the runs of any source learn (``coopt --learning``)."""
        return any((s.manifest.get("config") or {}).get("learning") for s in self.sources)

    def of(self, *algorithms: str) -> list[Source]:
        return [s for s in self.sources if s.algorithm in algorithms]

    def pools(self, *algorithms: str) -> Iterator[tuple[Source, pd.DataFrame]]:
        """(source, its pool table) for each source of the given algorithms (all if none), one
        at a time so that only one pool table is in memory."""
        for source in self.sources:
            if not algorithms or source.algorithm in algorithms:
                yield source, source.pool()

    def _concat(self, kind: str) -> pd.DataFrame:
        if kind not in self._cache:
            frames = [s.small(kind) for s in self.sources]
            columns = ["algorithm", "source", *(CHAMPION_COLUMNS if kind == "champions" else BODY_BEST_COLUMNS)]
            self._cache[kind] = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=columns)
        return self._cache[kind]

    def champions(self) -> pd.DataFrame:
        """algorithm, source, run, uid, body_id, fitness: one row per run of every source."""
        return self._concat("champions")

    def body_best(self) -> pd.DataFrame:
        """algorithm, source, run, body_id, best_fitness."""
        return self._concat("body_best")

    @classmethod
    def from_frames(cls, sets: list[dict]) -> "CooptRecords":
        """In-memory records: one dict per source with ``algorithm``, ``pool`` and optionally
        ``champions``, ``body_best`` (DataFrames) and ``manifest``."""
        sources = []
        for i, s in enumerate(sets):
            if s["algorithm"] not in ALGORITHMS:
                raise RecordsError(f"unknown algorithm {s['algorithm']!r}; expected {ALGORITHMS}")
            frames = {k: s[k] for k in ("pool", "champions", "body_best") if k in s}
            manifest = s.get("manifest", {"kind": "coopt", "config": {"algorithm": s["algorithm"]}})
            sources.append(Source(i, s["algorithm"], manifest, None, frames))
        return cls(sources)


def read_runs(directories) -> CooptRecords:
    """Opens ``cli.py coopt`` output directories (tables are read when an analysis needs them).

    Raises:
        RecordsError: if a directory is missing or its manifest is not a coopt manifest.
    """
    sources = []
    for i, directory in enumerate(directories):
        directory = Path(directory)
        if not directory.is_dir():
            raise RecordsError(f"{directory}: no such records directory")
        manifest = _read_manifest(directory)
        algorithm = manifest.get("algorithm", (manifest.get("config") or {}).get("algorithm"))
        if manifest.get("kind") != "coopt" or algorithm not in ALGORITHMS:
            raise RecordsError(f"{directory}: not a coopt manifest (kind {manifest.get('kind')!r}, "
                               f"algorithm {algorithm!r})")
        sources.append(Source(i, algorithm, manifest, directory))
    return CooptRecords(sources)
