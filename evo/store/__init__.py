"""The generic record store: atomic files, a manifest naming format and version, range-named chunks.

A record directory holds ``manifest.json`` (``format``, ``format_version`` and whatever the
writer adds: kind, configuration) and Parquet chunk files named ``<prefix>-<lo>-<hi>.parquet``
for a half-open range ``lo..hi-1`` of rows, morphologies or generations. Every file is written
atomically (temporary file, fsync, ``os.replace``), so a reader or a resumed writer never sees
a partial file; the debris of a killed write (``*.tmp-<pid>``) is removed on resume. Chunks carry
Parquet page checksums, verified on every read, so a flipped bit in a data page is an error
rather than a wrong number (files written before checksums still read). Errors name the file,
what is wrong with it and what to do: one line each, ``RecordFileError`` or a subclass. Both the landscape records (``evo.landscape.records``) and the
co-optimization records (``evo.coopt.records``) are stores of this kind.

This module needs only numpy, pyarrow and ``voxtaichi.npy``, so ``analysis`` can import the
record readers.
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

from voxtaichi.npy import READ_ERRORS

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


def same_table(a: pa.Table, b: pa.Table) -> bool:
    """Whether two tables hold the same columns and values, floats compared bit for bit (so a
    NaN equals itself, which ``Table.equals`` denies): a recomputed chunk must be the stored one."""
    if a.schema != b.schema or a.num_rows != b.num_rows:
        return False
    for name in a.column_names:
        x, y = a[name], b[name]
        if pa.types.is_floating(x.type) and x.null_count == y.null_count == 0:
            x, y = x.to_numpy(), y.to_numpy()
            bits = f"u{x.dtype.itemsize}"
            if not np.array_equal(x.view(bits), y.view(bits)):
                return False
        elif not x.equals(y):
            return False
    return True


def write_table_atomic(table: pa.Table, path) -> None:
    """Writes a Parquet file (zstd, page checksums) atomically."""
    atomic_replace(path, lambda tmp: pq.write_table(table, tmp, compression="zstd",
                                                    write_page_checksum=True))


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


_MANIFEST_HINT = "the manifest is corrupt: restore it from a copy or use a new directory"


def read_manifest(directory, *, format: str, version: int,
                  error: type[RecordFileError] = RecordFileError,
                  fields: Mapping[str, type | tuple] | None = None,
                  upgrades: Mapping[int, Callable[[dict], dict]] | None = None) -> dict | None:
    """The manifest of a directory, or None when it has none.

    Args:
        upgrades: per older format version, a function turning such a manifest into one of
            the version after it (applied in turn up to ``version``), so that records of an
            older schema read as the current one.
        fields: types of the manifest's fields (a tuple: any of them; ``None`` in it admits
            a null or missing field); a bool never passes for an int.

    Raises:
        error: if the manifest is not valid JSON, not of ``format``, of another version, or a
            field is missing or of another type.
    """
    path = Path(directory) / MANIFEST
    if not path.exists():
        return None
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise error(f"{path}: not a readable JSON manifest ({short(e)}); {_MANIFEST_HINT}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != format:
        found = (f"format {manifest.get('format')!r:.40}" if isinstance(manifest, dict)
                 else f"a JSON {type(manifest).__name__}")
        raise error(f"{path}: not a {format} manifest ({found}); give a {format} directory")
    while manifest.get("format_version") in (upgrades or {}) and manifest["format_version"] < version:
        manifest = {**upgrades[manifest["format_version"]](manifest),
                    "format_version": manifest["format_version"] + 1}
    if manifest.get("format_version") != version:
        raise error(f"{path}: format version {manifest.get('format_version')!r:.40}, "
                    f"this code reads {version}; use the voxtaichi version that wrote it")
    for name, kinds in (fields or {}).items():
        kinds = kinds if isinstance(kinds, tuple) else (kinds,)
        value = manifest.get(name)
        if not any(value is None if k is None else isinstance(value, k) and
                   not (isinstance(value, bool) and k is not bool) for k in kinds):
            expected = " or ".join("null" if k is None else k.__name__ for k in kinds)
            got = f"{type(value).__name__} {value!r:.40}" if name in manifest else "missing"
            raise error(f"{path}: field {name!r} is {got}, expected {expected}; {_MANIFEST_HINT}")
    return manifest


def list_column(matrix, n: int, value_type: pa.DataType) -> pa.ListArray:
    """(n, k) matrix (k may be 0) -> list<value_type> array of n rows, without Python loops."""
    matrix = np.asarray(matrix, dtype=value_type.to_pandas_dtype())
    matrix = np.ascontiguousarray(matrix.reshape(n, -1) if matrix.size else matrix.reshape(n, 0))
    offsets = pa.array(np.arange(n + 1, dtype=np.int32) * matrix.shape[1])
    return pa.ListArray.from_arrays(offsets, pa.array(matrix.reshape(-1), type=value_type))


def range_chunk_name(prefix: str, lo: int, hi: int) -> str:
    """File name of the chunk holding range lo..hi-1, e.g. ``part-000000000-000001000.parquet``."""
    return f"{prefix}-{lo:09d}-{hi:09d}.parquet"


def chunk_range(path, prefix: str) -> tuple[int, int] | None:
    """(lo, hi) of a chunk file named ``<prefix>-<lo>-<hi>.parquet``, else None."""
    match = re.fullmatch(rf"{re.escape(prefix)}-(\d{{9}})-(\d{{9}})\.parquet", Path(path).name)
    return (int(match[1]), int(match[2])) if match else None


def range_chunks(directory, prefix: str, error: type[RecordFileError] = RecordFileError
                 ) -> list[tuple[int, int, Path]]:
    """Finished chunk files ``<prefix>-<lo>-<hi>.parquet`` of a directory as (lo, hi, path), by lo.

    Raises:
        error: if two chunks overlap or a name has hi <= lo.
    """
    found = []
    for path in Path(directory).iterdir():
        bounds = chunk_range(path, prefix)
        if bounds:
            if bounds[1] <= bounds[0]:
                raise error(f"{path}: chunk name has an empty range")
            found.append((*bounds, path))
    found.sort()
    for (_, hi, a), (lo, _, b) in zip(found, found[1:]):
        if lo < hi:
            raise error(f"{a} and {b} overlap: the directory mixes two runs")
    return found


# what pyarrow raises on a malformed file: Arrow errors, and for a damaged footer OSError,
# KeyError, IndexError or (thrift) UnicodeDecodeError
_PARQUET_ERRORS = (OSError, KeyError, IndexError, ValueError, TypeError, pa.ArrowException)


def _fail(error, path, problem: str, hint: str = ""):
    raise error(f"{path}: {problem}" + (f"; {hint}" if hint else ""))


def check_schema(path, required: Mapping[str, pa.DataType],
                 optional: Mapping[str, pa.DataType] | None = None, *, what: str = "chunk",
                 error: type[RecordFileError] = RecordFileError, hint: str = "") -> pa.Schema:
    """Reads a Parquet file's footer and checks its columns and types.

    Args:
        path: the file.
        required: columns it must have, with their types.
        optional: columns it may have, with their types.
        what: what the file should be, for the message (e.g. "landscape chunk").
        hint: what to do about a bad file, appended to the message.

    Returns:
        The file's schema.

    Raises:
        error: naming the file, if it is not Parquet, lacks a column or has a wrong type.
    """
    try:
        schema = pq.read_schema(path)
    except FileNotFoundError:
        _fail(error, path, "no such file", hint)
    except _PARQUET_ERRORS as e:
        _fail(error, path, f"not a readable Parquet file ({type(e).__name__}: {short(e)})", hint)
    for name, kind in {**required, **(optional or {})}.items():
        if name in required and name not in schema.names:
            _fail(error, path, f"not a {what} (no column {name!r})", hint)
        if name in schema.names and not schema.field(name).type.equals(kind):
            _fail(error, path, f"column {name!r} has type {schema.field(name).type}, "
                               f"expected {kind}", hint)
    return schema


def short(e: Exception) -> str:
    """An exception's text on one line, at most 120 characters. A decoding error says only that
    the file is binary: where its first bad byte lies depends on the writer's version."""
    if isinstance(e, UnicodeDecodeError):
        return "binary data, not UTF-8 text"
    return " ".join(str(e).split())[:120]


def check_chunks(paths, required: Mapping[str, pa.DataType],
                 optional: Mapping[str, pa.DataType] | None = None, *, what: str = "chunk",
                 error: type[RecordFileError] = RecordFileError, hint: str = "") -> list[str]:
    """Checks every chunk's schema (``check_schema``) and that all have the same columns.

    Returns:
        The column names of the first chunk, in file order.

    Raises:
        error: naming the first bad file.
    """
    paths = list(paths)
    if not paths:
        return []
    schemas = [check_schema(p, required, optional, what=what, error=error, hint=hint)
               for p in paths]
    names = set(schemas[0].names)
    for path, schema in zip(paths, schemas):
        if set(schema.names) != names:
            _fail(error, path, f"columns {sorted(schema.names)} differ from "
                               f"{Path(paths[0]).name}'s {sorted(names)}", hint)
    return list(schemas[0].names)


def read_tables(paths, columns, error: type[RecordFileError] = RecordFileError,
                filters=None, check: Callable[[Path, pa.Table], None] | None = None,
                hint: str = "") -> pa.Table:
    """Reads ``columns`` of Parquet files, verifying page checksums, and concatenates them.

    The footer's row counts (the file's and its row groups') must agree with each other and with
    the rows read: a flipped bit in one would otherwise drop rows silently. Filters are applied
    after reading, never by the footer's statistics, which no checksum covers.

    Args:
        paths: the files, concatenated in this order.
        columns: column names to read (None: all).
        error: raised, naming the file, on a read failure.
        filters: optional row filter (e.g. ``[("run", "in", [1, 3])]``), applied after ``check``.
        check: called with each file's path and table, to check its values.
        hint: what to do about a bad file, appended to the message.
    """
    tables = []
    for path in paths:
        try:
            meta = pq.read_metadata(path)
            table = pq.read_table(path, columns=None if columns is None else list(columns),
                                  page_checksum_verification=True)
        except FileNotFoundError:
            _fail(error, path, "no such file", hint)
        except _PARQUET_ERRORS as e:
            _fail(error, path, f"unreadable ({type(e).__name__}: {short(e)})", hint)
        counts = {meta.num_rows, len(table),
                  sum(meta.row_group(i).num_rows for i in range(meta.num_row_groups))}
        if len(counts) > 1:
            _fail(error, path, f"its footer's row counts disagree ({sorted(counts)})", hint)
        if check is not None:
            check(Path(path), table)
        tables.append(table if filters is None else table.filter(pq.filters_to_expression(filters)))
    return pa.concat_tables(tables)


def _values(column) -> np.ndarray:
    """A column's values as NumPy; list columns flattened."""
    column = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    if pa.types.is_list(column.type):
        column = column.flatten()
    return column.to_numpy(zero_copy_only=False)


def check_values(path, table: pa.Table, error: type[RecordFileError] = RecordFileError,
                 hint: str = "", *, keys=(), minimum: Mapping[str, int] | None = None,
                 finite=(), nan_ok=(), nullable=(), one_value=(), equal_lengths=()) -> None:
    """Checks a table's values; the rules name columns and skip those the table lacks.

    Args:
        path: the file (or directory) the table came from, for the message.
        table: the rows.
        keys: the rows must be strictly increasing in these columns (sorted, no repeats).
        minimum: {column: smallest allowed value}.
        finite: float columns (list columns too) that hold no infinity, nor NaN unless in
            ``nan_ok``.
        nullable: columns that may hold nulls; every other column may not.
        one_value: columns holding the same value on every row.
        equal_lengths: list columns whose rows all have the same length.

    Raises:
        error: naming the file, the column and what is wrong, then ``hint``.
    """
    names = set(table.column_names)
    for name in table.column_names:
        column = table[name]
        nulls = column.null_count + (column.combine_chunks().flatten().null_count
                                     if pa.types.is_list(column.type) else 0)
        if nulls and name not in nullable:
            _fail(error, path, f"column {name!r} holds {nulls} null value(s)", hint)
    for name, low in (minimum or {}).items():
        values = _values(table[name]) if name in names else ()
        if len(values) and values.min() < low:
            _fail(error, path, f"column {name!r} holds {values.min()}, below {low}", hint)
    for name in (n for n in finite if n in names):
        values = _values(table[name])
        bad = ~np.isfinite(values) & (~np.isnan(values) if name in nan_ok else True)
        if bad.any():
            _fail(error, path, f"column {name!r} holds {values[bad][0]}", hint)
    for name in (n for n in one_value if n in names):
        if len(table[name].unique()) > 1:
            _fail(error, path, f"column {name!r} holds several values "
                               f"{table[name].unique()[:3].to_pylist()}", hint)
    for name in (n for n in equal_lengths if n in names):
        lengths = _values(table[name].combine_chunks().value_lengths()) if len(table) else ()
        if len(lengths) and lengths.min() != lengths.max():
            _fail(error, path, f"column {name!r} has rows of lengths {lengths.min()} to "
                               f"{lengths.max()}", hint)
    if keys and all(k in names for k in keys) and len(table) > 1:
        greater, equal = np.zeros(len(table) - 1, bool), np.ones(len(table) - 1, bool)
        for key in keys:
            values = _values(table[key])
            greater |= equal & (values[1:] > values[:-1])
            equal &= values[1:] == values[:-1]
        if not greater.all():
            row = int(np.flatnonzero(~greater)[0]) + 1
            _fail(error, path, f"rows are not sorted by ({', '.join(keys)}) without repeats "
                               f"(row {row})", hint)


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


def load_arrays(path, error: type[RecordFileError] = RecordFileError,
                hint: str = "", names=None) -> dict[str, np.ndarray]:
    """Loads a ``save_arrays`` file (only the arrays ``names``, if given); never unpickles.
    Zip CRCs catch flipped bits.

    Raises:
        error: if the file is missing, not an ``.npz`` archive, or holds object arrays.
    """
    try:
        with open(path, "rb") as f:
            zipped = f.read(4) == b"PK\x03\x04"
        if zipped:  # np.load would take anything else for a pickle
            with np.load(path, allow_pickle=False) as data:
                return {name: data[name] for name in (data.files if names is None else names)}
    except FileNotFoundError:
        _fail(error, path, "no such file", hint)
    except (*READ_ERRORS, KeyError, zipfile.BadZipFile, NotImplementedError) as e:
        _fail(error, path, f"not a readable array archive ({type(e).__name__}: {short(e)})",
              hint)
    _fail(error, path, "not an array archive (no zip header)", hint)


def check_arrays(path, arrays: Mapping[str, np.ndarray], expected: Mapping[str, np.ndarray],
                 error: type[RecordFileError] = RecordFileError, hint: str = "") -> None:
    """Checks named arrays against templates: none missing, none extra, the same dtype, rank
    and trailing shape (a wrong dtype would otherwise be cast silently), floats finite or NaN.

    Raises:
        error: naming the file and the first bad array, then ``hint``.
    """
    missing = sorted(set(expected) - set(arrays))
    extra = sorted(set(arrays) - set(expected))
    if missing or extra:
        _fail(error, path, f"arrays {missing[:3]} missing, {extra[:3]} unexpected", hint)
    for name, template in expected.items():
        a = arrays[name]
        if a.dtype != template.dtype or a.shape[1:] != template.shape[1:] or a.ndim != template.ndim:
            shape = ("n", *template.shape[1:]) if template.ndim else ()
            _fail(error, path, f"array {name!r} is {a.dtype} of shape {a.shape}, expected "
                               f"{template.dtype} of shape ({', '.join(map(str, shape))})", hint)
        if a.dtype.kind == "f" and np.isinf(a).any():
            _fail(error, path, f"array {name!r} holds infinities", hint)


def check_output_dir(directory, what: str, error: type[RecordFileError] = RecordFileError,
                     ignore=()) -> bool:
    """Refuses an output path that cannot hold ``what`` records: a file, or a non-empty
    directory without a manifest (files named in ``ignore`` do not count). Creates nothing.

    Returns:
        Whether the directory holds a manifest (records to resume or refuse).

    Raises:
        error: naming the path and why.
    """
    path = Path(directory)
    if path.exists() and not path.is_dir():
        raise error(f"{path} exists and is not a directory; use a new or empty directory")
    if not path.is_dir():
        return False
    if (path / MANIFEST).exists():
        return True
    if any(p.name not in ignore for p in path.iterdir()):
        raise error(f"{path} is not empty and holds no {what} (no {MANIFEST}); use a new or "
                    "empty directory")
    return False
