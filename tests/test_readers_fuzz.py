"""Every reader against bad input: the project's one-line error naming the file, or the data.

Readers and the kinds of bad input each is fed (``CASES`` below, plus ``truncated`` and
``bit-flipped`` drawn by hypothesis; docs/bad_input.md lists the message each gets):

* landscape chunk (``records.read_landscape_table``), pool chunk (``coopt_records.load_pool``),
  champions and body-best tables: empty, truncated, bit-flipped, foreign (PNG, JSON, another
  store's Parquet), wrong schema, wrong dtype, NaN-filled, infinities, nulls, unsorted, repeated
  keys, out-of-range values, ragged lists, rows missing.
* landscape and co-opt manifests: empty, truncated, bit-flipped, foreign, wrong schema, wrong
  field types, NaN.
* co-opt checkpoint (``checkpoint.npz``): empty, truncated, bit-flipped, foreign, missing and
  unexpected arrays, wrong dtype, wrong shape, NaN and infinities.
* the paper's ``raw_results.npy`` and ``updated_results.pkl``: empty, truncated, bit-flipped,
  foreign, wrong schema, wrong dtype, NaN-filled, code-running pickles.
* id lists (text, ``.npy``) and controller ``.npy`` files: empty, truncated, bit-flipped,
  foreign, wrong dtype, wrong shape, NaN, non-integers, negative, out-of-grid, non-viable.

A reader either returns complete valid data or raises its error class (a ``ValueError``, so the
CLI prints one line); any other exception fails the test. Where the file carries checksums
(Parquet pages, zip CRCs), a bit flip either leaves the load exactly equal to the original or
is refused. Plain .npy, pickles, JSON and text carry none: a flip there may decode into other
valid data, which the reader's checks then judge like any input.

The example budget comes from the hypothesis profile (tests/conftest.py): small by default,
``HYPOTHESIS_PROFILE=long`` for a long run.
"""

from __future__ import annotations

import dataclasses
import json
import pickle
import shutil
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from evo.coopt import driver as coopt_driver, records as rec
from evo.coopt.algorithms import CooptConfig, make_optimizer
from evo.landscape import paper_files, records
from evo.landscape.id_lists import IdListError, read_ids
from evo.landscape.sweep import SweepConfig, run_sweep
from test_sweep import toy_evaluate
from voxtaichi.mlp import mlp_dims
from voxtaichi.morphology import enumerate_viable
from voxtaichi.render import WeightsFileError, load_weights

PNG = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x00\x00\x00\x01\x08\x06\x00\x00\x00"
COOPT = CooptConfig("afpo", grid="2x2", n_runs=2, generations=4, checkpoint_every=2)
VIABLE = enumerate_viable("2x2")
N_WEIGHTS = mlp_dims((2, 2)).n_params


@dataclasses.dataclass(frozen=True)
class Reader:
    """A reader under test: the fixture folder, the file it reads there, how to call it."""

    folder: str
    target: str
    read: Callable[[Path], object]
    error: type[Exception]
    checksummed: bool  # a flipped bit is caught unless harmless


def _states(directory: Path):
    states, _ = coopt_driver._load_checkpoint(directory, make_optimizer(COOPT), COOPT.runs,
                                              coopt_driver._Spending.fresh(COOPT))
    return [s.to_arrays() for s in states]


READERS = {
    "landscape chunk": Reader("landscape", records.chunk_name(0, 10),
                              lambda d: records.read_landscape_table(d, with_weights=True),
                              records.LandscapeFileError, True),
    "landscape manifest": Reader("landscape", "manifest.json", records.read_manifest,
                                 records.LandscapeFileError, False),
    "pool chunk": Reader("coopt", rec.pool_chunk_name(2, 4),
                         lambda d: rec.load_pool(d, allow_partial=True), rec.CooptFileError, True),
    "champions": Reader("coopt", rec.CHAMPIONS, rec.load_champions, rec.CooptFileError, True),
    "body-best": Reader("coopt", rec.BODY_BEST, rec.load_body_best, rec.CooptFileError, True),
    "co-opt manifest": Reader("coopt", "manifest.json", rec.read_coopt_manifest,
                              rec.CooptFileError, False),
    "checkpoint": Reader("coopt", rec.CHECKPOINT, _states, rec.CooptFileError, True),
    "raw_results.npy": Reader("paper", "raw_results.npy",
                              lambda d: paper_files.read_raw_results(d / "raw_results.npy"),
                              paper_files.MalformedFileError, False),
    "updated_results.pkl": Reader("paper", "updated_results.pkl", lambda d: paper_files.read_published(
        d / "raw_results.npy", d / "updated_results.pkl"), paper_files.MalformedFileError, False),
    "id list (text)": Reader("inputs", "ids.txt", lambda d: read_ids(d / "ids.txt", "2x2"),
                             IdListError, False),
    "id list (.npy)": Reader("inputs", "ids.npy", lambda d: read_ids(d / "ids.npy", "2x2"),
                             IdListError, False),
    "controller .npy": Reader("inputs", "weights.npy",
                              lambda d: load_weights(d / "weights.npy", (2, 2)),
                              WeightsFileError, False),
}


@pytest.fixture(scope="module")
def materials(tmp_path_factory):
    """Valid files of every reader, one folder per kind."""
    return make_materials(tmp_path_factory.mktemp("materials"))


def make_materials(root: Path) -> Path:
    """Writes valid files of every reader under ``root``, one folder per kind."""
    quiet = dict(progress=False, log=lambda m: None)
    run_sweep(SweepConfig(grid="2x2", generations=2, pop_size=3, batch_size=10, chunk_size=10,
                          save_controllers=True, limit=10), root / "landscape",
              evaluate=toy_evaluate, episodes_per_s=1e4, **quiet)
    coopt_driver.run_coopt(COOPT, root / "coopt", evaluate=toy_evaluate, episodes_per_s=1e4,
                           **quiet)
    paper = root / "paper"
    paper.mkdir()
    rng = np.random.default_rng(0)
    ids = VIABLE[:6]
    np.save(paper / "raw_results.npy", {int(i): rng.normal(size=5) for i in ids},
            allow_pickle=True)
    with open(paper / "updated_results.pkl", "wb") as f:
        pickle.dump({int(i): float(rng.normal()) for i in ids}, f)
    inputs = root / "inputs"
    inputs.mkdir()
    (inputs / "ids.txt").write_text("\n".join(str(i) for i in VIABLE[:5]) + "\n")
    np.save(inputs / "ids.npy", VIABLE[:5])
    np.save(inputs / "weights.npy", rng.normal(size=N_WEIGHTS))
    return root


@pytest.fixture
def workdir(materials, tmp_path):
    """A fresh copy of the materials."""
    shutil.copytree(materials, tmp_path / "m")
    return tmp_path / "m"


def _target(materials: Path, workdir: Path, name: str) -> tuple[Reader, Path, Path, bytes]:
    """The reader, its folder and file in ``workdir`` (restored), and the file's valid bytes."""
    reader = READERS[name]
    whole = (materials / reader.folder / reader.target).read_bytes()
    path = workdir / reader.folder / reader.target
    path.write_bytes(whole)
    return reader, workdir / reader.folder, path, whole


def _equal(a, b) -> bool:
    if isinstance(a, pa.Table):
        return a.equals(b)
    if hasattr(a, "columns"):  # a DataFrame; weights cells hold arrays
        return list(a.columns) == list(b.columns) and len(a) == len(b) and all(
            np.array_equal(np.stack(a[c]), np.stack(b[c]), equal_nan=True)
            if len(a) and isinstance(a[c].iloc[0], np.ndarray) else a[c].equals(b[c])
            for c in a.columns)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if dataclasses.is_dataclass(a):
        return _equal(dataclasses.asdict(a), dataclasses.asdict(b))
    if isinstance(a, np.ndarray) or a is None:
        return np.array_equal(a, b, equal_nan=True) if a is not None else b is None
    return a == b


def _refused(reader: Reader, folder: Path, path: Path) -> str:
    """Calls the reader, which must raise its own one-line error naming the file."""
    with pytest.raises(reader.error) as info:
        reader.read(folder)
    message = str(info.value)
    assert "\n" not in message and path.name in message, message
    return message


def _equal_or_refused(reader: Reader, folder: Path, path: Path, original) -> bool:
    """Refused as in ``_refused`` (True), or read equal to the original (checksummed files)
    or read as valid data (files without checksums) (False)."""
    try:
        result = reader.read(folder)
    except reader.error as e:
        assert "\n" not in str(e) and path.name in str(e), str(e)
        return True
    assert not reader.checksummed or _equal(result, original), "a corrupted file read as other data"
    return False


# --- bad input made by hand ---------------------------------------------------------------------

def _parquet(fn):
    def mutate(path: Path):
        pq.write_table(fn(pq.read_table(path)), path)
    return mutate


def _set(name, values):
    def fn(table):
        return table.set_column(table.column_names.index(name), name, values(table))
    return fn


def _json(fn):
    def mutate(path: Path):
        path.write_text(json.dumps(fn(json.loads(path.read_text()))))
    return mutate


def _arrays(fn):
    def mutate(path: Path):
        arrays = dict(np.load(path))
        fn(arrays)
        with open(path, "wb") as f:
            np.savez(f, **arrays)
    return mutate


def _bytes(data: bytes):
    return lambda path: path.write_bytes(data)


def _nan(table, name):
    return pa.array(np.full(len(table), np.nan))


def _ragged(table):
    return pa.array([[0.5] * (1 + i % 2) for i in range(len(table))], pa.list_(pa.float32()))


FOREIGN = {"foreign: PNG": _bytes(PNG), "foreign: JSON": _bytes(b'{"format": "other"}'),
           "foreign: other Parquet": lambda p: pq.write_table(pa.table({"x": [1, 2]}), p),
           "empty": _bytes(b"")}
SHUFFLE = lambda t: t.take(pa.array(np.arange(len(t))[::-1]))  # noqa: E731
REPEAT = lambda t: pa.concat_tables([t, t.slice(0, 1)])  # noqa: E731

CASES = {
    "landscape chunk": {
        **FOREIGN,
        "wrong schema: no best_fitness": _parquet(lambda t: t.drop_columns(["best_fitness"])),
        "wrong dtype: best_fitness float32": _parquet(_set("best_fitness",
                                                           lambda t: t["best_fitness"].cast(pa.float32()))),
        "wrong dtype: morphology_id float": _parquet(_set("morphology_id",
                                                          lambda t: t["morphology_id"].cast(pa.float64()))),
        "NaN-filled: best_fitness": _parquet(_set("best_fitness", lambda t: _nan(t, "best_fitness"))),
        "infinity in best_fitness": _parquet(_set("best_fitness", lambda t: pa.array(
            np.r_[np.inf, t["best_fitness"].to_numpy()[1:]]))),
        "nulls in n_active": _parquet(_set("n_active", lambda t: pa.array(
            [None] + t["n_active"].to_pylist()[1:], pa.int64()))),
        "unsorted ids": _parquet(SHUFFLE),
        "repeated id": _parquet(REPEAT),
        "rows missing": _parquet(lambda t: t.slice(0, 7)),
        "id beyond the grid": _parquet(_set("morphology_id", lambda t: pa.array(
            np.r_[t["morphology_id"].to_numpy()[:-1], 5 ** 4]))),
        "ragged trajectories": _parquet(_set(records.TRAJECTORY, _ragged)),
        "two grids": _parquet(_set("grid", lambda t: pa.array(["2x2"] * (len(t) - 1) + ["3x3"]))),
    },
    "landscape manifest": {
        **FOREIGN,
        "wrong schema: a list": _json(lambda m: [m]),
        "wrong schema: another format": _json(lambda m: {**m, "format": "voxtaichi-coopt"}),
        "wrong dtype: n_morphologies a string": _json(lambda m: {**m, "n_morphologies": "10"}),
        "wrong dtype: config a list": _json(lambda m: {**m, "config": [1, 2]}),
        "NaN: n_morphologies": _json(lambda m: {**m, "n_morphologies": float("nan")}),
    },
    "pool chunk": {
        **FOREIGN,
        "wrong schema: no fitness": _parquet(lambda t: t.drop_columns(["fitness"])),
        "wrong dtype: uid float": _parquet(_set("uid", lambda t: t["uid"].cast(pa.float64()))),
        "NaN-filled: fitness (read: failed evaluations)": _parquet(_set("fitness",
                                                                        lambda t: _nan(t, "fitness"))),
        "infinity in fitness": _parquet(_set("fitness", lambda t: pa.array(
            np.r_[-np.inf, t["fitness"].to_numpy()[1:]]))),
        "nulls in body_id": _parquet(_set("body_id", lambda t: pa.array(
            [None] + t["body_id"].to_pylist()[1:], pa.int64()))),
        "unsorted rows": _parquet(SHUFFLE),
        "repeated row": _parquet(REPEAT),
        "a generation missing": _parquet(lambda t: t.filter(pa.compute.equal(t["generation"], 2))),
        "slot missing": _parquet(lambda t: t.slice(1)),
        "generation outside the chunk": _parquet(_set("generation", lambda t: pa.array(
            t["generation"].to_numpy() + 2))),
        "run not in the manifest": _parquet(_set("run", lambda t: pa.array(t["run"].to_numpy() + 5))),
        "unknown mutation": _parquet(_set("mutation", lambda t: pa.array(["x"] * len(t)))),
        "another algorithm": _parquet(_set("algorithm", lambda t: pa.array(["mip"] * len(t)))),
    },
    "champions": {
        **FOREIGN,
        "wrong dtype: fitness float32": _parquet(_set("fitness", lambda t: t["fitness"].cast(pa.float32()))),
        "NaN-filled: weights": _parquet(_set("weights", lambda t: pa.array(
            [[np.nan] * 3] * len(t), pa.list_(pa.float64())))),
        "ragged weights": _parquet(_set("weights", lambda t: pa.array(
            [[0.0] * (1 + i) for i in range(len(t))], pa.list_(pa.float64())))),
        "a run missing": _parquet(lambda t: t.slice(1)),
        "repeated run": _parquet(REPEAT),
    },
    "body-best": {
        **FOREIGN,
        "wrong schema: no best_fitness": _parquet(lambda t: t.drop_columns(["best_fitness"])),
        "NaN-filled (read: bodies that always failed)": _parquet(_set("best_fitness",
                                                                      lambda t: _nan(t, "best_fitness"))),
        "unsorted rows": _parquet(SHUFFLE),
        "negative body_id": _parquet(_set("body_id", lambda t: pa.array(-t["body_id"].to_numpy() - 1))),
    },
    "co-opt manifest": {
        **FOREIGN,
        "wrong schema: no runs": _json(lambda m: {k: v for k, v in m.items() if k != "runs"}),
        "wrong schema: another version": _json(lambda m: {**m, "format_version": 99}),
        "wrong dtype: runs strings": _json(lambda m: {**m, "runs": ["0", "1"]}),
        "wrong dtype: complete a string": _json(lambda m: {**m, "complete": "yes"}),
        "wrong dtype: config a string": _json(lambda m: {**m, "config": "afpo"}),
        "NaN: runs": _json(lambda m: {**m, "runs": [float("nan")]}),
    },
    "checkpoint": {
        **FOREIGN,
        "wrong schema: an array missing": _arrays(lambda a: a.pop("run0.rng_state")),
        "wrong schema: an extra array": _arrays(lambda a: a.update(extra=np.zeros(2))),
        "wrong schema: other runs": _arrays(lambda a: a.update(runs=np.array([0, 7]))),
        "wrong dtype: uid float": _arrays(lambda a: a.update({"run0.population.uid": a[
            "run0.population.uid"].astype(float)})),
        "wrong dtype: rng_state int64": _arrays(lambda a: a.update({"run0.rng_state": a[
            "run0.rng_state"].astype(np.int64)})),
        "wrong shape: weights": _arrays(lambda a: a.update({"run1.population.weights": a[
            "run1.population.weights"][:, :3]})),
        "NaN-filled: weights": _arrays(lambda a: a.update({"run0.population.weights": np.full_like(
            a["run0.population.weights"], np.nan)})),
        "infinite fitness": _arrays(lambda a: a.update({"run0.population.fitness": np.full_like(
            a["run0.population.fitness"], np.inf)})),
        "generation disagrees": _arrays(lambda a: a.update(generation=np.int64(2))),
    },
    "raw_results.npy": {
        **FOREIGN,
        "wrong schema: an array, not a dict": lambda p: np.save(p, np.arange(5.0)),
        "wrong schema: string keys": lambda p: np.save(p, {"a": [1.0]}, allow_pickle=True),
        "wrong dtype: string values": lambda p: np.save(p, {int(VIABLE[0]): "x"}, allow_pickle=True),
        "ragged trajectories": lambda p: np.save(p, {int(VIABLE[0]): [1.0], int(VIABLE[1]): [1.0, 2.0]},
                                                 allow_pickle=True),
        "code-running pickle": lambda p: p.write_bytes(b"cos\nsystem\n(S'true'\ntR."),
        "NaN-filled (read: the paper's failed runs)": lambda p: np.save(
            p, {int(i): np.full(5, np.nan) for i in VIABLE[:6]}, allow_pickle=True),
    },
    "updated_results.pkl": {
        **FOREIGN,
        "wrong schema: a list": lambda p: p.write_bytes(pickle.dumps([1.0])),
        "wrong schema: other ids": lambda p: p.write_bytes(pickle.dumps({int(VIABLE[9]): 1.0})),
        "wrong dtype: string values": lambda p: p.write_bytes(pickle.dumps(
            {int(i): "x" for i in VIABLE[:6]})),
        "code-running pickle": lambda p: p.write_bytes(b"cos\nsystem\n(S'true'\ntR."),
    },
    "id list (text)": {
        **FOREIGN,
        "non-integer": _bytes(b"17\n1.5\n"),
        "negative": _bytes(b"-3\n"),
        "out of the grid": _bytes(f"{5 ** 4}\n".encode()),
        "not viable": _bytes(b"0\n"),
        "words": _bytes(b"seventeen\n"),
    },
    "id list (.npy)": {
        **FOREIGN,
        "wrong dtype: float": lambda p: np.save(p, VIABLE[:3].astype(float)),
        "NaN-filled": lambda p: np.save(p, np.full(3, np.nan)),
        "wrong shape: 2-D": lambda p: np.save(p, VIABLE[:4].reshape(2, 2)),
        "object array (pickle)": lambda p: np.save(p, np.array([1, "a"], object), allow_pickle=True),
        "no ids": lambda p: np.save(p, np.zeros(0, np.int64)),
        "negative": lambda p: np.save(p, np.array([-1])),
        "not viable": lambda p: np.save(p, np.array([0])),
    },
    "controller .npy": {
        **FOREIGN,
        "wrong length": lambda p: np.save(p, np.zeros(N_WEIGHTS - 1)),
        "wrong shape: 2-D": lambda p: np.save(p, np.zeros((2, N_WEIGHTS))),
        "wrong dtype: int": lambda p: np.save(p, np.zeros(N_WEIGHTS, np.int64)),
        "wrong dtype: complex": lambda p: np.save(p, np.zeros(N_WEIGHTS, complex)),
        "object array (pickle)": lambda p: np.save(p, np.array([None] * N_WEIGHTS), allow_pickle=True),
        "NaN-filled": lambda p: np.save(p, np.full(N_WEIGHTS, np.nan)),
        "infinity": lambda p: np.save(p, np.r_[np.inf, np.zeros(N_WEIGHTS - 1)]),
        "an .npz archive": lambda p: p.write_bytes(_npz_bytes(p)),
    },
}
ACCEPTED = "(read:"  # cases whose input is valid data: read as it is


def _npz_bytes(path: Path) -> bytes:
    tmp = path.with_name("tmp.npz")
    np.savez(tmp, w=np.zeros(N_WEIGHTS))
    return tmp.read_bytes()


def kinds_per_reader() -> dict[str, int]:
    """Kinds of bad input tried per reader: the hand-made cases plus truncated and bit-flipped."""
    return {name: len(cases) + 2 for name, cases in CASES.items()}


@pytest.mark.parametrize("name,kind", [(n, k) for n, cases in CASES.items() for k in cases])
def test_bad_input_gets_the_readers_one_line_error(materials, workdir, name, kind):
    reader, folder, path, _ = _target(materials, workdir, name)
    CASES[name][kind](path)
    if ACCEPTED in kind:
        reader.read(folder)          # valid data: read as it is
    else:
        _refused(reader, folder, path)


# --- bad input drawn by hypothesis --------------------------------------------------------------

def _every_reader_fuzzed(test):
    """``test`` for every reader, on examples hypothesis draws (the profile sets how many)."""
    test = settings(suppress_health_check=[HealthCheck.function_scoped_fixture],
                    deadline=None)(given(data=st.data())(test))
    return pytest.mark.parametrize("name", list(READERS))(test)


@_every_reader_fuzzed
def test_truncated_files_are_refused(materials, workdir, name, data):
    reader, folder, path, whole = _target(materials, workdir, name)
    original = reader.read(folder)
    cut = data.draw(st.integers(0, len(whole) - 1), label="length kept")
    path.write_bytes(whole[:cut])
    if name == "id list (text)" or not whole[cut:].strip():
        # text has no length header: a cut at a separator or inside an id leaves another list,
        # which must still be valid; a cut of trailing whitespace changes nothing
        _equal_or_refused(reader, folder, path, original)
    else:
        _refused(reader, folder, path)


@_every_reader_fuzzed
def test_flipped_bits_are_refused_or_harmless(materials, workdir, name, data):
    reader, folder, path, whole = _target(materials, workdir, name)
    original = reader.read(folder)
    flipped = bytearray(whole)
    flipped[data.draw(st.integers(0, len(whole) - 1), label="byte")] ^= 1 << data.draw(
        st.integers(0, 7), label="bit")
    path.write_bytes(bytes(flipped))
    _equal_or_refused(reader, folder, path, original)


# --- the messages docs/bad_input.md promises -----------------------------------------------------

BAD_INPUT_MD = Path(__file__).resolve().parents[1] / "docs" / "bad_input.md"


def _documented() -> tuple[dict[str, dict[str, str]], dict[str, str], dict[str, int], str]:
    """docs/bad_input.md: per reader its {bad input: message} rows and its hint, the closing
    table's kinds tried per reader, and the whole text."""
    text = BAD_INPUT_MD.read_text()
    closing, rest = text.split("## Closing figures", 1)[1].split("## Every input and its message", 1)
    kinds = {}
    for line in closing.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("| ") and len(cells) == 2 and cells[1].isdigit():
            kinds[cells[0]] = int(cells[1])
    rows: dict[str, dict[str, str]] = {}
    hints: dict[str, str] = {}
    section = None
    for line in rest.splitlines():
        if line.startswith("### "):
            section = line[4:].strip()
            rows[section] = {}
        elif section and line.startswith("*(hint)*: "):
            hints[section] = line[len("*(hint)*: "):].rstrip(".")
        elif section and line.startswith("| ") and not line.startswith("| bad input |"):
            kind, message = line[2:].rstrip(" |").split(" | ", 1)
            rows[section][kind] = message
    return rows, hints, kinds, text


def _as_documented(message: str, folder: Path, hint: str | None) -> str:
    """A reader's message as the doc prints it: the directory left out, the hint as *(hint)*."""
    message = message.replace(f"{folder}/", "")
    if hint and message.endswith(f"; {hint}"):
        return f"`{message[:-len(hint) - 2]}`; *(hint)*"
    return f"`{message}`"


def test_each_reader_prints_what_docs_bad_input_md_lists(materials, workdir, monkeypatch):
    """For every hand-made bad input, the exact line its reader prints (or that it reads it as
    valid data) is the one docs/bad_input.md documents, and the doc's closing figures count the
    kinds this file tries. The readers get paths relative to the working directory, as the doc
    shows them. (The truncated and bit-flipped rows are examples of what hypothesis draws, and
    are not compared.)"""
    rows, hints, kinds, text = _documented()
    assert set(rows) == set(kinds) == set(CASES) == set(READERS)
    assert kinds == kinds_per_reader()
    assert f"feeds {len(READERS)} readers {sum(kinds.values())} kinds of bad input" in " ".join(text.split())
    monkeypatch.chdir(workdir)
    wrong = {}
    for name, cases in CASES.items():
        for kind, mutate in cases.items():
            reader, _, path, _ = _target(materials, workdir, name)
            folder = Path(reader.folder)
            mutate(path)
            try:
                reader.read(folder)
                printed = "read: valid data"
            except reader.error as e:
                printed = _as_documented(str(e), folder, hints.get(name))
            if rows[name].get(kind) != printed:
                wrong[f"{name}: {kind}"] = {"docs/bad_input.md": rows[name].get(kind), "printed": printed}
    assert not wrong, json.dumps(wrong, indent=1)


# --- a resume over a corrupted chunk ------------------------------------------------------------

def test_a_flipped_bit_in_a_data_page_is_refused(materials, workdir):
    reader, folder, path, whole = _target(materials, workdir, "landscape chunk")
    column = pq.ParquetFile(path).metadata.row_group(0).column(4)  # best_fitness
    assert column.path_in_schema == "best_fitness"
    flipped = bytearray(whole)
    flipped[column.data_page_offset + column.total_compressed_size - 1] ^= 4  # in the page data
    path.write_bytes(bytes(flipped))
    assert "unreadable" in _refused(reader, folder, path)


def test_a_resumed_sweep_names_a_corrupted_chunk_and_recomputes_exactly_its_rows(tmp_path):
    config = SweepConfig(grid="2x2", generations=2, pop_size=3, batch_size=5, chunk_size=5,
                         save_controllers=True, limit=15)

    def sweep():
        return run_sweep(config, tmp_path / "out", evaluate=toy_evaluate, progress=False,
                         episodes_per_s=1e4, log=lambda m: None)
    sweep()
    whole = records.read_landscape_table(tmp_path / "out", with_weights=True)
    victim = tmp_path / "out" / records.chunk_name(5, 10)
    original = pq.read_table(victim)
    victim.write_bytes(victim.read_bytes()[:-100])
    with pytest.raises(records.LandscapeFileError,
                       match=rf"{victim.name}: .*move it aside .* recomputes exactly"):
        sweep()
    victim.rename(tmp_path / "aside.parquet")
    summary = sweep()
    assert (summary.n_done_before, summary.n_run, summary.n_chunks_written) == (10, 5, 1)
    assert pq.read_table(victim).equals(original)
    assert records.read_landscape_table(tmp_path / "out", with_weights=True).equals(whole)


_CALLS_LEFT = [None]


def interrupting_evaluate(bodies, weights, precision="f64", arch="cpu"):
    """toy_evaluate that raises KeyboardInterrupt (as Ctrl-C) once ``_CALLS_LEFT`` runs out."""
    if _CALLS_LEFT[0] is not None:
        _CALLS_LEFT[0] -= 1
        if _CALLS_LEFT[0] < 0:
            _CALLS_LEFT[0] = None
            raise KeyboardInterrupt
    return toy_evaluate(bodies, weights)


def test_a_resumed_coopt_names_a_corrupted_chunk_and_recomputes_it_identically(tmp_path):
    config = CooptConfig("afpo", grid="2x2", n_runs=2, generations=8, checkpoint_every=2)

    def coopt(out):
        return coopt_driver.run_coopt(config, out, evaluate=interrupting_evaluate, progress=False,
                                      episodes_per_s=1e4, log=lambda m: None)
    coopt(tmp_path / "whole")
    out = tmp_path / "out"
    _CALLS_LEFT[0] = 7                          # generations 0..6: chunks 0..5, checkpoint at 6
    with pytest.raises(KeyboardInterrupt):
        coopt(out)
    victim = out / rec.pool_chunk_name(2, 4)
    victim.write_bytes(victim.read_bytes()[:-100])
    with pytest.raises(rec.CooptFileError, match=rf"{victim.name}: .*move it aside together "
                                                 rf"with {rec.CHECKPOINT}"):
        coopt(out)
    victim.rename(tmp_path / "aside.parquet")
    with pytest.raises(rec.CooptFileError, match=f"move {rec.CHECKPOINT} aside"):
        coopt(out)                              # the checkpoint alone cannot fill the gap
    (out / rec.CHECKPOINT).rename(tmp_path / "aside.npz")
    kept = {p.name: p.stat().st_mtime_ns for p in out.glob("pool-*")}
    summary = coopt(out)
    assert summary.first_generation == 0
    assert all((out / n).stat().st_mtime_ns == t for n, t in kept.items())  # checked, not rewritten
    for path in sorted((tmp_path / "whole").glob("*.parquet")):
        assert pq.read_table(out / path.name).equals(pq.read_table(path)), path.name


def test_a_final_table_moved_aside_is_rewritten_by_a_rerun(materials, workdir):
    out = workdir / "coopt"
    before = pq.read_table(out / rec.CHAMPIONS)
    (out / rec.CHAMPIONS).rename(workdir / "aside.parquet")
    summary = coopt_driver.run_coopt(COOPT, out, evaluate=toy_evaluate, progress=False,
                                     episodes_per_s=1e4, log=lambda m: None)
    assert summary.n_generations_run == 0
    assert pq.read_table(out / rec.CHAMPIONS).equals(before)
