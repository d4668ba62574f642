"""Joining the shards of one sweep (``sweep --shard I/N``) into the landscape of the whole.

A cluster without Ray (SLURM array jobs, as the paper's landscape was computed) runs a sweep
as N independent jobs, each training one contiguous block of the selection into a directory
of its own. A row depends only on its morphology id and the result-defining settings, so the
blocks put back in order are the rows of a single-machine sweep. ``merge_shards`` checks that
the directories are the N shards of one sweep (same settings, each shard once, each complete,
their ids the blocks of the selection) and writes that landscape, chunked as a single-machine
sweep with ``batch_size`` a multiple of ``chunk_size`` would chunk it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa

from evo import rundir
from evo.landscape import records
from evo.landscape.sweep import SweepConfig, select_ids, sweep_manifest
from evo.progress import default_log


class ShardError(ValueError):
    """The directories given are not the complete, distinct shards of one sweep."""


@dataclasses.dataclass(frozen=True)
class Shard:
    """One shard directory: its place among the shards and its stored chunk files."""

    directory: Path
    index: int
    config: SweepConfig
    manifest: dict
    chunks: list


def _read_shard(directory) -> Shard:
    directory = Path(directory)
    manifest = records.read_manifest(directory)
    if manifest is None or manifest.get("kind") != "sweep":
        raise ShardError(f"{directory}: not a sweep directory (no sweep manifest)")
    stored = dict(manifest.get("config", {}))
    if not stored.get("shard"):
        raise ShardError(f"{directory}: a whole sweep, not a shard (made without --shard I/N)")
    fields = {f.name for f in dataclasses.fields(SweepConfig)}
    try:
        config = SweepConfig(**{k: (tuple(v) if k in ("ids", "shard") and v is not None else v)
                                for k, v in stored.items() if k in fields})
    except (TypeError, ValueError) as e:
        raise ShardError(f"{directory}: its manifest's settings are not a sweep's ({e})") from None
    return Shard(directory, config.shard[0], config, manifest, records.chunk_files(directory))


def _check_complete(shard: Shard) -> np.ndarray:
    """The shard's ids, checked to be its block of the selection and all stored."""
    ids = select_ids(shard.config)
    end = 0
    for lo, hi, path in shard.chunks:
        if lo != end:
            raise ShardError(f"{shard.directory}: rows {end}..{lo - 1} of its {len(ids):,} are not "
                             "stored: the shard is unfinished (rerun its sweep command)")
        end = hi
    if end != len(ids):
        raise ShardError(f"{shard.directory}: {end:,} of its {len(ids):,} rows stored: the shard is "
                         "unfinished (rerun its sweep command)")
    return ids


def check_shards(directories) -> tuple[list[Shard], SweepConfig, dict]:
    """The shards in order, the whole sweep's configuration and its manifest.

    Raises:
        ShardError: naming the first directory that is not a shard of the same sweep, a shard
            given twice or missing, or one that is unfinished.
    """
    shards = [_read_shard(d) for d in directories]
    if not shards:
        raise ShardError("give the shard directories to merge")
    first = shards[0]
    whole = dataclasses.replace(first.config, shard=None)
    count = first.config.shard[1]
    for s in shards[1:]:
        diff = rundir.differences(
            dataclasses.replace(s.config, shard=None).to_dict(), whole.to_dict(),
            ignored=("batch_size", "chunk_size"))
        diff += [f"{k}: {s.manifest.get(k)!r} against {first.manifest.get(k)!r}"
                 for k in ("trainer", "task", "evaluator", "evaluator_version")
                 if s.manifest.get(k) != first.manifest.get(k)]
        if diff or s.config.shard[1] != count:
            diff = diff or [f"shard count: {s.config.shard[1]} against {count}"]
            raise ShardError(f"{s.directory} is a shard of another sweep than {first.directory}: "
                             f"{'; '.join(diff)}")
    by_index = {}
    for s in shards:
        if s.index in by_index:
            raise ShardError(f"shard {s.index}/{count} given twice: {by_index[s.index].directory} "
                             f"and {s.directory}")
        by_index[s.index] = s
    missing = sorted(set(range(count)) - set(by_index))
    if missing:
        raise ShardError(f"shard(s) {', '.join(f'{i}/{count}' for i in missing)} missing: give all "
                         f"{count} shard directories")
    shards = [by_index[i] for i in range(count)]
    ids = np.concatenate([_check_complete(s) for s in shards])
    if not np.array_equal(ids, select_ids(whole)):
        raise ShardError("the shards' ids are not the blocks of the sweep's selection")
    manifest = sweep_manifest(whole, first.manifest.get("evaluator"),
                              first.manifest.get("evaluator_version"), len(ids))
    return shards, whole, manifest


def _write(table: pa.Table, path: Path) -> None:
    """Writes rows read back from shards as a sweep writes them (its schema, whose list items
    Parquet renames on reading, and one array per column): the same file bytes."""
    names = table.column_names
    schema = records.landscape_schema(records.WEIGHTS in names, records.UPDATED in names)
    records.write_table_atomic(table.cast(schema).combine_chunks(), path)


def merge_shards(directories, out_dir, log: Callable[[str], None] | None = None) -> int:
    """Writes the landscape of the whole sweep from its shard directories; returns its rows.

    Raises:
        ShardError: see ``check_shards``.
        LandscapeFileError: if ``out_dir`` cannot be a new landscape directory, or a chunk
            of a shard is unreadable.
    """
    log = log or default_log
    out_dir = Path(out_dir)
    shards, whole, manifest = check_shards(directories)
    records.check_output_dir(out_dir)
    if records.read_manifest(out_dir) is not None:
        raise ShardError(f"{out_dir} already holds a landscape; merge into a new directory")
    size, lo, pending = whole.chunk_size, 0, []
    with rundir.writing(out_dir, "landscape merge", log):
        records.write_manifest(out_dir, manifest)
        for s in shards:
            for _, _, path in s.chunks:
                pending.append(records.read_chunks([path], records.check_chunk(path).names))
                buffered = sum(len(t) for t in pending)
                while buffered and (lo + buffered) // size > lo // size:   # a boundary is filled
                    table = pa.concat_tables(pending)
                    hi = (lo // size + 1) * size
                    _write(table.slice(0, hi - lo), out_dir / records.chunk_name(lo, hi))
                    pending, lo = [table.slice(hi - lo)], hi
                    buffered = len(pending[0])
        if pending and sum(len(t) for t in pending):
            table = pa.concat_tables(pending)
            _write(table, out_dir / records.chunk_name(lo, lo + len(table)))
            lo += len(table)
    log(f"merged {len(shards)} shards into {out_dir}: {lo:,} morphologies")
    return lo
