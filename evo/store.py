"""The generic record store: atomic files, a manifest naming format and version, range-named chunks.

A record directory holds ``manifest.json`` (``format``, ``format_version`` and whatever the
writer adds: kind, configuration) and Parquet chunk files named ``<prefix>-<lo>-<hi>.parquet``
for a half-open range ``lo..hi-1`` of rows, morphologies or generations. Every file is written
atomically (temporary file, fsync, ``os.replace``), so a reader or a resumed writer never sees
a partial file; the debris of a killed write (``*.tmp-<pid>``) is removed on resume. Errors
name the file and what is wrong with it. Both the landscape records (``evo.records``) and the
co-optimization records (``evo.coopt_records``) are stores of this kind.

This module needs only numpy and pyarrow, so ``analysis`` can import the record readers.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import zipfile
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

MANIFEST = "manifest.json"


class RecordFileError(ValueError):
    """A record directory or file is missing, corrupt or foreign; the message names the file."""


class RecordWriteError(OSError):
    """A record file could not be written or removed (disk full, read-only directory, ...).

    Raised instead of the bare OSError so that a run can stop with one line that names the
    file and says how to go on; every file written before is intact.
    """

    @classmethod
    def of(cls, path, error: OSError, doing: str = "write") -> "RecordWriteError":
        reason = error.strerror or str(error)
        name = errno.errorcode.get(error.errno, "") if error.errno else ""
        out = cls(f"could not {doing} {path}: {reason}{f' ({name})' if name else ''}. Every file "
                  "written before is intact; free space or restore write access, then rerun the "
                  "same command to continue from what is stored")
        out.errno = error.errno
        return out


def atomic_replace(path, write: Callable[[Path], None]) -> None:
    """Writes via ``write(tmp_path)``, fsyncs, then renames over ``path``.

    Readers see either the old file or the complete new one, never a partial file.

    Raises:
        RecordWriteError: if the file cannot be written (no temporary file is left behind).
    """
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except RecordWriteError:
        raise
    except OSError as e:
        raise RecordWriteError.of(path, e) from e
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)


def remove_file(path) -> None:
    """Deletes a file if it exists.

    Raises:
        RecordWriteError: if it exists and cannot be deleted.
    """
    try:
        Path(path).unlink(missing_ok=True)
    except OSError as e:
        raise RecordWriteError.of(path, e, "remove") from e


def write_table_atomic(table: pa.Table, path) -> None:
    """Writes a Parquet file (zstd) atomically."""
    atomic_replace(path, lambda tmp: pq.write_table(table, tmp, compression="zstd"))


def write_json_atomic(path, payload) -> None:
    """Writes a JSON file (indented, sorted keys) atomically."""
    text = json.dumps(payload, indent=2, sort_keys=True) + "\n"
    atomic_replace(path, lambda tmp: Path(tmp).write_text(text))


def remove_partial_files(directory) -> int:
    """Deletes temporary files left by an interrupted atomic write; returns how many."""
    removed = 0
    for path in Path(directory).glob("*.tmp-*"):
        path.unlink(missing_ok=True)
        removed += 1
    return removed


def write_manifest(directory, manifest: Mapping, *, format: str, version: int) -> None:
    """Writes ``manifest.json`` atomically, adding ``format`` and ``format_version``."""
    write_json_atomic(Path(directory) / MANIFEST,
                      {"format": format, "format_version": version, **manifest})


def read_manifest(directory, *, format: str, version: int,
                  error: type[RecordFileError] = RecordFileError) -> dict | None:
    """The manifest of a directory, or None when it has none.

    Raises:
        error: if the manifest is not valid JSON, not of ``format``, or of another version.
    """
    path = Path(directory) / MANIFEST
    if not path.exists():
        return None
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise error(f"{path}: not a readable JSON manifest ({e})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != format:
        raise error(f"{path}: not a {format} manifest")
    if manifest.get("format_version") != version:
        raise error(f"{path}: format version {manifest.get('format_version')!r}, "
                    f"this code reads {version}")
    return manifest


def range_chunk_name(prefix: str, lo: int, hi: int) -> str:
    """File name of the chunk holding range lo..hi-1, e.g. ``part-000000000-000001000.parquet``."""
    return f"{prefix}-{lo:09d}-{hi:09d}.parquet"


def range_chunks(directory, prefix: str, error: type[RecordFileError] = RecordFileError
                 ) -> list[tuple[int, int, Path]]:
    """Finished chunk files ``<prefix>-<lo>-<hi>.parquet`` of a directory as (lo, hi, path), by lo.

    Raises:
        error: if two chunks overlap or a name has hi <= lo.
    """
    pattern = re.compile(rf"^{re.escape(prefix)}-(\d{{9}})-(\d{{9}})\.parquet$")
    found = []
    for path in Path(directory).iterdir():
        match = pattern.match(path.name)
        if match:
            lo, hi = int(match[1]), int(match[2])
            if hi <= lo:
                raise error(f"{path}: chunk name has an empty range")
            found.append((lo, hi, path))
    found.sort()
    for (_, hi, a), (lo, _, b) in zip(found, found[1:]):
        if lo < hi:
            raise error(f"{a} and {b} overlap: the directory mixes two runs")
    return found


def check_schema(path, required: Mapping[str, pa.DataType],
                 optional: Mapping[str, pa.DataType] | None = None, *, what: str = "chunk",
                 error: type[RecordFileError] = RecordFileError) -> pa.Schema:
    """Reads a Parquet file's footer and checks its columns and types.

    Args:
        path: the file.
        required: columns it must have, with their types.
        optional: columns it may have, with their types.
        what: what the file should be, for the message (e.g. "landscape chunk").

    Returns:
        The file's schema.

    Raises:
        error: naming the file, if it is not Parquet, lacks a column or has a wrong type.
    """
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowException) as e:
        raise error(f"{path}: not a readable Parquet file ({e})") from None
    for name, kind in {**required, **(optional or {})}.items():
        if name in required and name not in schema.names:
            raise error(f"{path}: not a {what} (no column {name!r})")
        if name in schema.names and not schema.field(name).type.equals(kind):
            raise error(f"{path}: column {name!r} has type {schema.field(name).type}, "
                        f"expected {kind}")
    return schema


def check_chunks(paths, required: Mapping[str, pa.DataType],
                 optional: Mapping[str, pa.DataType] | None = None, *, what: str = "chunk",
                 error: type[RecordFileError] = RecordFileError) -> list[str]:
    """Checks every chunk's schema (``check_schema``) and that all have the same columns.

    Returns:
        The column names of the first chunk, in file order.

    Raises:
        error: naming the first bad file.
    """
    paths = list(paths)
    schemas = [check_schema(p, required, optional, what=what, error=error) for p in paths]
    names = set(schemas[0].names)
    for path, schema in zip(paths, schemas):
        if set(schema.names) != names:
            raise error(f"{path}: columns {sorted(schema.names)} differ from "
                        f"{Path(paths[0]).name}'s {sorted(names)}")
    return list(schemas[0].names)


def read_tables(paths, columns, error: type[RecordFileError] = RecordFileError,
                filters=None) -> pa.Table:
    """Reads ``columns`` of Parquet files and concatenates them in the order given.

    Args:
        paths: the files.
        columns: column names to read.
        error: raised, naming the file, on a read failure.
        filters: optional pyarrow row filter (e.g. ``[("run", "in", [1, 3])]``).
    """
    tables = []
    for path in paths:
        try:
            tables.append(pq.read_table(path, columns=list(columns), filters=filters))
        except (OSError, KeyError, pa.ArrowException) as e:
            raise error(f"{path}: unreadable ({e})") from None
    return pa.concat_tables(tables)


def save_arrays(path, arrays: Mapping[str, np.ndarray]) -> None:
    """Saves named NumPy arrays as one ``.npz`` file atomically (numeric and bool dtypes only)."""
    for name, value in arrays.items():
        if np.asarray(value).dtype.kind not in "biuf":
            raise TypeError(f"array {name!r} has dtype {np.asarray(value).dtype}; only numbers "
                            "and booleans are stored")

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, **{k: np.asarray(v) for k, v in arrays.items()})
    atomic_replace(path, write)


def load_arrays(path, error: type[RecordFileError] = RecordFileError) -> dict[str, np.ndarray]:
    """Loads a ``save_arrays`` file; never unpickles.

    Raises:
        error: if the file is missing, not an ``.npz`` archive, or holds object arrays.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise error(f"{path}: not a readable array archive ({e})") from None
