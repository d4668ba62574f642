"""evo.landscape.sweep, evo.landscape.records and evo.landscape.paper_files: storage, resume, determinism, import/export."""

import errno
import os
import pickle
import random
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from evo import store
from evo.landscape import paper_files, records
from evo.landscape.records import LandscapeFileError, fitness_matrix, load_landscape
from evo.landscape.sweep import (SweepConfig, SweepConfigError, estimate_cost, run_sweep, select_ids)
from evo.store import locking
from voxtaichi.morphology import InvalidBodyError, bodies_from_ids, enumerate_viable

TESTS_DIR = Path(__file__).resolve().parent
ROOT = TESTS_DIR.parent


def toy_evaluate(bodies, weights, precision="f64", arch="cpu"):
    """Cheap deterministic stand-in for the simulator: each row depends on its own body and weights."""
    code = bodies.reshape(len(bodies), -1).astype(np.float64) @ (np.arange(bodies[0].size) + 1.0)
    direction = np.cos(np.arange(weights.shape[1])[None, :] * (0.1 + 0.01 * code[:, None]))
    fitness = np.tanh(np.sum(weights * direction, axis=1) / 10.0) - 0.001 * code
    return {"fitness": fitness, "env_steps": np.full(len(weights), 500)}


def slow_toy_evaluate(bodies, weights, precision="f64", arch="cpu"):
    """toy_evaluate plus a pause per call, so a subprocess sweep can be killed midway."""
    time.sleep(0.02)
    return toy_evaluate(bodies, weights, precision, arch)


def toy_config(**overrides):
    base = dict(grid="2x2", generations=4, pop_size=5, batch_size=4, chunk_size=5,
                save_controllers=True, limit=23)
    return SweepConfig(**{**base, **overrides})


def quiet_run(config, out_dir, **kwargs):
    lines = []
    kwargs.setdefault("evaluate", toy_evaluate)
    kwargs.setdefault("episodes_per_s", 1000.0)
    summary = run_sweep(config, out_dir, progress=False, log=lines.append, **kwargs)
    return summary, lines


def assert_same_rows(a: pd.DataFrame, b: pd.DataFrame):
    assert list(a.columns) == list(b.columns)
    scalars = [c for c in a.columns if not isinstance(a[c].dtype, pd.ArrowDtype)]
    pd.testing.assert_frame_equal(a[scalars].reset_index(drop=True), b[scalars].reset_index(drop=True))
    for column in set(a.columns) - set(scalars):
        np.testing.assert_array_equal(fitness_matrix(a, column), fitness_matrix(b, column))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference")
    quiet_run(toy_config(), out)
    return load_landscape(out, with_weights=True)


# --- configuration, selection, cost -------------------------------------------------------------

def test_selection_ids_sample_limit():
    assert len(select_ids(SweepConfig(grid="2x2"))) == 112
    ids = select_ids(SweepConfig(grid="2x2", sample=10, seed=3))
    assert len(ids) == 10 and np.all(np.diff(ids) > 0) and np.isin(ids, enumerate_viable("2x2")).all()
    assert np.array_equal(ids, select_ids(SweepConfig(grid="2x2", sample=10, seed=3)))
    assert not np.array_equal(ids, select_ids(SweepConfig(grid="2x2", sample=10, seed=4)))
    assert select_ids(SweepConfig(grid="2x2", limit=7)).tolist() == enumerate_viable("2x2")[:7].tolist()
    assert select_ids(SweepConfig(grid="3x3", ids=(118, 93, 93))).tolist() == [93, 118]
    with pytest.raises(InvalidBodyError, match="not viable"):
        select_ids(SweepConfig(grid="3x3", ids=(0, 93)))
    with pytest.raises(ValueError):
        SweepConfig(batch_size=0)


def test_cost_of_the_paper_sweep():
    cost = estimate_cost(SweepConfig(), episodes_per_s=1e5)
    assert cost.n_morphologies == 1_305_840
    assert cost.episodes == 1_305_840 * (20 + 299 * 21) == 8_225_486_160
    assert cost.env_steps == cost.episodes * 500
    assert cost.substeps == cost.env_steps * 30
    assert cost.seconds == pytest.approx(cost.episodes / 1e5)
    assert "8,225,486,160 episodes" in cost.describe()


# --- storage and loading ------------------------------------------------------------------------

def test_sweep_writes_chunked_parquet_dataset(tmp_path, reference):
    summary, lines = quiet_run(toy_config(), tmp_path)
    assert summary.n_run == 23 and summary.n_chunks_written == 9 and summary.complete
    assert any("episodes" in line and "estimated" in line for line in lines)
    names = sorted(p.name for p in tmp_path.iterdir() if p.name != locking.LOCK)  # the lock file stays
    # each batch of 4 is stored when it ends, split where a multiple of chunk_size=5 falls in it
    bounds = [0, 4, 5, 8, 10, 12, 15, 16, 20, 23]
    chunks = [records.chunk_name(lo, hi) for lo, hi in zip(bounds, bounds[1:])]
    assert names == ["manifest.json"] + chunks
    schema = pq.read_schema(tmp_path / names[1])
    assert schema.field("morphology_id").type == pa.int64()
    assert schema.field("fitness_per_generation").type == pa.list_(pa.float32())
    assert schema.field("best_weights").type == pa.list_(pa.float64())
    frame = load_landscape(tmp_path, with_weights=True)
    assert frame["morphology_id"].tolist() == enumerate_viable("2x2")[:23].tolist()
    assert (frame["grid"] == "2x2").all() and (frame["seed"] == 0).all()
    assert (frame["n_active"] >= 3).all() and (frame["n_active"] + frame["n_passive"] <= 4).all()
    traj = fitness_matrix(frame)
    assert traj.shape == (23, 4) and traj.dtype == np.float32
    np.testing.assert_array_equal(traj[:, -1], frame["best_fitness"].to_numpy().astype(np.float32))
    assert_same_rows(frame, reference)
    assert "best_weights" not in load_landscape(tmp_path).columns


def test_best_weights_reproduce_best_fitness(reference):
    bodies = bodies_from_ids(reference["morphology_id"].to_numpy(), "2x2")
    again = toy_evaluate(bodies, fitness_matrix(reference, "best_weights"))["fitness"]
    np.testing.assert_array_equal(again, reference["best_fitness"].to_numpy())


def test_results_ignore_batch_and_chunk_sizes(tmp_path, reference):
    for i, (batch, chunk) in enumerate([(1, 100), (7, 2), (23, 3)]):
        quiet_run(toy_config(batch_size=batch, chunk_size=chunk), tmp_path / str(i))
        assert_same_rows(load_landscape(tmp_path / str(i), with_weights=True), reference)


def test_second_run_does_nothing_and_says_so(tmp_path):
    quiet_run(toy_config(), tmp_path)
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    summary, lines = quiet_run(toy_config(batch_size=9), tmp_path)   # layout-only change: same sweep
    assert summary.n_run == 0 and summary.complete
    assert any("nothing to do" in line for line in lines)
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == before


def test_different_config_is_refused_naming_fields(tmp_path):
    quiet_run(toy_config(), tmp_path)
    fields = r"sigma: stored 0\.1, requested 0\.2.*seed: stored 0, requested 1"
    with pytest.raises(SweepConfigError, match=fields):
        quiet_run(toy_config(sigma=0.2, seed=1), tmp_path)
    with pytest.raises(SweepConfigError, match="evaluator"):
        quiet_run(toy_config(), tmp_path, evaluate=slow_toy_evaluate)


def test_resume_after_losing_chunks_with_another_chunk_size(tmp_path, reference):
    quiet_run(toy_config(batch_size=5), tmp_path)   # files of 5 rows, as the old layout wrote
    for name in [records.chunk_name(5, 10), records.chunk_name(15, 20), records.chunk_name(20, 23)]:
        (tmp_path / name).unlink()
    (tmp_path / "part-x.parquet.tmp-123").write_bytes(b"partial")   # debris of a killed write
    summary, _ = quiet_run(toy_config(chunk_size=2), tmp_path)
    assert summary.n_done_before == 10 and summary.n_run == 13
    assert not list(tmp_path.glob("*.tmp-*"))
    assert_same_rows(load_landscape(tmp_path, with_weights=True), reference)


def test_resume_after_sigkill_matches_uninterrupted_run(tmp_path):
    config = toy_config(batch_size=2, chunk_size=2, generations=6)
    script = textwrap.dedent(f"""
        import sys
        sys.path[:0] = [{str(ROOT)!r}, {str(TESTS_DIR)!r}]
        from test_sweep import slow_toy_evaluate, toy_config
        from evo.landscape.sweep import run_sweep
        run_sweep(toy_config(batch_size=2, chunk_size=2, generations=6), sys.argv[1],
                  evaluate=slow_toy_evaluate, progress=False, episodes_per_s=1000.0)
    """)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", script, str(out)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not (out.exists() and records.chunk_files(out)):
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    n_before = len(records.chunk_files(out))
    assert 0 < n_before < 12                                    # killed midway
    resumed = subprocess.run([sys.executable, "-c", script, str(out)], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert "already done" in resumed.stderr
    quiet_run(config, tmp_path / "whole")   # same rows as slow_toy_evaluate, without the pauses
    assert_same_rows(load_landscape(out, with_weights=True),
                     load_landscape(tmp_path / "whole", with_weights=True))


def test_kill_in_the_middle_of_a_batch_continues_from_its_checkpoint(tmp_path):
    overrides = dict(batch_size=8, limit=8, generations=40)    # one batch: no chunk before its end
    script = textwrap.dedent(f"""
        import sys
        sys.path[:0] = [{str(ROOT)!r}, {str(TESTS_DIR)!r}]
        from test_sweep import slow_toy_evaluate, toy_config
        from evo.landscape.sweep import run_sweep
        run_sweep(toy_config(**{overrides!r}), sys.argv[1], evaluate=slow_toy_evaluate,
                  progress=False, episodes_per_s=1000.0, checkpoint_seconds=1e-9)
    """)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", script, str(out)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not (out.exists() and list(out.glob("checkpoint-*.npz"))):
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline
        time.sleep(0.01)
    time.sleep(random.Random().uniform(0, 0.2))               # a random moment of the batch
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not records.chunk_files(out)                        # killed in the middle of the batch
    [checkpoint] = out.glob("checkpoint-*.npz")
    assert checkpoint.name == "checkpoint-000000000-000000008.npz"
    generation = int(store.load_arrays(checkpoint)["state.generation"])
    assert 1 <= generation < 40
    resumed = subprocess.run([sys.executable, "-c", script, str(out)], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert "continuing 8 morphologies from 1 checkpoint(s) at generation(s)" in resumed.stderr
    assert not list(out.glob("checkpoint-*")) and not list(out.glob("*.tmp-*"))
    quiet_run(toy_config(**overrides), tmp_path / "whole", checkpoint_seconds=0)
    assert_same_rows(load_landscape(out, with_weights=True),
                     load_landscape(tmp_path / "whole", with_weights=True))


def test_checkpoints_of_other_settings_or_finished_batches_are_not_continued(tmp_path, reference):
    quiet_run(toy_config(batch_size=5), tmp_path, checkpoint_seconds=0)
    (tmp_path / records.chunk_name(5, 10)).unlink()
    (tmp_path / "checkpoint-000000005-000000010.npz").write_bytes(b"garbage")
    store.save_arrays(tmp_path / "checkpoint-000000000-000000005.npz", {"x": np.zeros(1)})
    summary, lines = quiet_run(toy_config(batch_size=5), tmp_path)
    assert summary.n_run == 5
    assert any("ignoring and removing" in line and "checkpoint-000000005-000000010.npz" in line
               for line in lines)
    assert not list(tmp_path.glob("checkpoint-*"))            # the finished batch's one is gone too
    assert_same_rows(load_landscape(tmp_path, with_weights=True), reference)


def failing_writes(monkeypatch, pattern: str, k: int, error: OSError) -> list:
    """Makes the k-th atomic write of a file whose name matches ``pattern`` fail with ``error``,
    after writing part of it (as a full disk does). Returns the paths seen."""
    real, seen = store.atomic_replace, []

    def flaky(path, write):
        if re.search(pattern, Path(path).name):
            seen.append(Path(path))
            if len(seen) == k:
                def write(tmp):
                    Path(tmp).write_bytes(b"partial")
                    raise error
        return real(path, write)
    monkeypatch.setattr(store, "atomic_replace", flaky)
    return seen


DISK_FULL = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
READ_ONLY = PermissionError(errno.EACCES, os.strerror(errno.EACCES))


@pytest.mark.parametrize("pattern, k, error", [("^part-", 3, DISK_FULL), ("^checkpoint-", 4, READ_ONLY),
                                               ("^manifest", 1, DISK_FULL)])
def test_a_failing_write_stops_the_sweep_and_a_rerun_completes_it(tmp_path, reference, monkeypatch,
                                                                  pattern, k, error):
    seen = failing_writes(monkeypatch, pattern, k, error)
    with pytest.raises(store.RecordWriteError, match=f"could not write .*{pattern.lstrip('^')}.*"
                       f"{error.strerror}.*rerun the same command") as raised:
        quiet_run(toy_config(), tmp_path, checkpoint_seconds=1e-9)   # after every generation
    assert raised.value.errno == error.errno and seen[-1].name in str(raised.value)
    assert not list(tmp_path.glob("*.tmp-*"))
    stored = records.chunk_files(tmp_path)
    for lo, hi, path in stored:                                 # every earlier chunk is intact
        records.check_chunk(path)
        for column in ("morphology_id", "best_fitness"):
            np.testing.assert_array_equal(records.read_column(path, column),
                                          reference[column].to_numpy()[lo:hi])
    monkeypatch.undo()
    summary, _ = quiet_run(toy_config(), tmp_path)
    assert summary.n_done_before == sum(hi - lo for lo, hi, _ in stored)
    assert_same_rows(load_landscape(tmp_path, with_weights=True), reference)


def test_cli_reports_a_full_disk_in_one_line(tmp_path, monkeypatch, reference):
    from typer.testing import CliRunner
    import evo.landscape.sweep
    sys.path.insert(0, str(ROOT))
    import cli

    real = evo.landscape.sweep.run_sweep
    monkeypatch.setattr(evo.landscape.sweep, "run_sweep", lambda *a, **kw: real(
        *a, **kw, evaluate=toy_evaluate, episodes_per_s=1e3, progress=False))
    args = ["sweep", "--grid", "2x2", "--generations", "4", "--pop", "5", "--limit", "23",
            "--batch-size", "4", "--chunk-size", "5", "--save-controllers", "--out", str(tmp_path)]
    write_atomically = store.atomic_replace
    failing_writes(monkeypatch, "^part-", 2, DISK_FULL)
    bad = CliRunner().invoke(cli.app, args)
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    last = bad.stderr.strip().splitlines()[-1]
    assert last.startswith(f"error: could not write {tmp_path / records.chunk_name(4, 5)}: "
                           "No space left on device (ENOSPC). Every file written before is intact")
    assert len(records.chunk_files(tmp_path)) == 1
    monkeypatch.setattr(store, "atomic_replace", write_atomically)   # space freed
    ok = CliRunner().invoke(cli.app, args)
    assert ok.exit_code == 0, ok.stderr
    assert_same_rows(load_landscape(tmp_path, with_weights=True), reference)


def test_ray_executor_matches_local(tmp_path, reference):
    pytest.importorskip("ray")
    summary, _ = quiet_run(toy_config(batch_size=6), tmp_path, executor="ray", num_cpus=2,
                           checkpoint_seconds=1e-9)           # the workers write checkpoints
    assert summary.complete and not list(tmp_path.glob("checkpoint-*"))
    assert_same_rows(load_landscape(tmp_path, with_weights=True), reference)


def test_ray_tasks_simulate_on_the_cpus_they_reserve():
    """Each task's Taichi gets as many threads as the CPUs it reserves (not every core of the
    node, which would oversubscribe it with one task per core)."""
    pytest.importorskip("ray")
    from evo.executors import RayExecutor
    with RayExecutor(num_cpus=2, cpus_per_task=2) as runner:
        [(_, threads)] = list(runner.map_unordered(os.getenv, [("VOXTAICHI_THREADS",)]))
    assert threads == "2"


def test_calibration_reports_measured_throughput(tmp_path):
    lines = []
    summary = run_sweep(toy_config(limit=4), tmp_path, evaluate=toy_evaluate, progress=False,
                        log=lines.append)
    assert summary.cost.episodes_per_s > 0 and summary.cost.seconds > 0
    assert "episodes/s" in lines[0]


def test_corrupt_or_foreign_files_get_clear_errors(tmp_path):
    quiet_run(toy_config(limit=10, batch_size=5), tmp_path)
    victim = tmp_path / records.chunk_name(5, 10)
    victim.write_bytes(b"not parquet at all")
    with pytest.raises(LandscapeFileError, match=victim.name):
        load_landscape(tmp_path)
    pq.write_table(pa.table({"x": [1, 2]}), victim)
    with pytest.raises(LandscapeFileError, match="not a landscape chunk"):
        load_landscape(tmp_path)
    with pytest.raises(LandscapeFileError):
        quiet_run(toy_config(limit=10), tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(LandscapeFileError, match="manifest"):
        load_landscape(tmp_path)
    with pytest.raises(LandscapeFileError, match="no such"):
        load_landscape(tmp_path / "missing")


# --- the real simulator -------------------------------------------------------------------------

def _real_evaluator():
    voxtaichi = pytest.importorskip("voxtaichi")
    if not hasattr(voxtaichi, "evaluate_mlp"):
        pytest.skip("voxtaichi.evaluate_mlp is not available")
    return voxtaichi.evaluate_mlp


# 6 ids x (4 or 5 candidates) = 24 or 30 robots: both fill one 32-robot simulator, compiled once.
REAL = dict(grid="2x2", pop_size=4, generations=2, batch_size=6, chunk_size=4, save_controllers=True,
            ids=tuple(int(i) for i in enumerate_viable("2x2")[::19][:6]))


def test_real_simulator_sweep_and_bitwise_reevaluation(tmp_path):
    evaluate = _real_evaluator()
    summary, lines = quiet_run(SweepConfig(**REAL), tmp_path, evaluate=None)
    assert summary.complete and summary.n_chunks_written == 2
    frame = load_landscape(tmp_path, with_weights=True)
    best = frame["best_fitness"].to_numpy()
    assert np.isfinite(best).all() and (best > -10).all() and (best < 5).all()
    # each best controller, re-run 5 times at other batch positions, gives its fitness bit for bit
    bodies = np.repeat(bodies_from_ids(frame["morphology_id"].to_numpy(), "2x2"), 5, axis=0)
    weights = np.repeat(fitness_matrix(frame, "best_weights"), 5, axis=0)
    again = evaluate(bodies[::-1].copy(), weights[::-1].copy())["fitness"][::-1]
    np.testing.assert_array_equal(again, np.repeat(best, 5))


def test_real_simulator_ray_and_batch_size_invariance(tmp_path):
    _real_evaluator()
    quiet_run(SweepConfig(**REAL), tmp_path / "local", evaluate=None)
    quiet_run(SweepConfig(**{**REAL, "batch_size": 3}), tmp_path / "small", evaluate=None)
    quiet_run(SweepConfig(**REAL), tmp_path / "ray", evaluate=None, executor="ray", num_cpus=2)
    local = load_landscape(tmp_path / "local", with_weights=True)
    assert_same_rows(local, load_landscape(tmp_path / "small", with_weights=True))
    assert_same_rows(local, load_landscape(tmp_path / "ray", with_weights=True))


# --- the paper's published files ----------------------------------------------------------------

def published_files(tmp_path, n=40, as_lists=False):
    rng = np.random.default_rng(0)
    ids = rng.choice(enumerate_viable("3x3"), n, replace=False)
    traj = -5 + np.cumsum(rng.random((n, 300)) * (rng.random((n, 300)) < 0.05), axis=1)
    raw = {int(i): (t.tolist() if as_lists else t) for i, t in zip(ids, traj)}
    updated = {int(i): float(t[-1] + (0.5 if k % 3 == 0 else 0.0))
               for k, (i, t) in enumerate(zip(ids, traj))}
    np.save(tmp_path / "raw_results.npy", raw, allow_pickle=True)
    with open(tmp_path / "updated_results.pkl", "wb") as f:
        pickle.dump(updated, f)
    return raw, updated


@pytest.mark.parametrize("as_lists", [False, True])
def test_import_export_round_trip(tmp_path, as_lists):
    raw, updated = published_files(tmp_path, as_lists=as_lists)
    n = paper_files.import_landscape(tmp_path / "raw_results.npy", tmp_path / "imported",
                                      tmp_path / "updated_results.pkl", chunk_size=16)
    assert n == 40 and len(records.chunk_files(tmp_path / "imported")) == 3
    frame = load_landscape(tmp_path / "imported")
    ids = sorted(raw)
    assert frame["morphology_id"].tolist() == ids
    np.testing.assert_array_equal(frame["best_fitness"], [max(raw[i]) for i in ids])
    np.testing.assert_array_equal(frame["updated_fitness"], [updated[i] for i in ids])
    np.testing.assert_array_equal(fitness_matrix(frame), np.array([raw[i] for i in ids], np.float32))
    assert frame["seed"].isna().all() and (frame["grid"] == "3x3").all()

    paper_files.export_landscape(tmp_path / "imported", tmp_path / "out.npy", tmp_path / "out.pkl")
    raw_back = np.load(tmp_path / "out.npy", allow_pickle=True).item()
    with open(tmp_path / "out.pkl", "rb") as f:
        updated_back = pickle.load(f)
    assert sorted(raw_back) == ids and updated_back == updated
    for i in ids:
        assert raw_back[i].dtype == np.float64 and raw_back[i].shape == (300,)
        np.testing.assert_array_equal(raw_back[i], np.float32(raw[i]).astype(np.float64))
    paper_files.import_landscape(tmp_path / "out.npy", tmp_path / "again", tmp_path / "out.pkl")
    again = load_landscape(tmp_path / "again")
    np.testing.assert_array_equal(fitness_matrix(again), fitness_matrix(frame))
    np.testing.assert_array_equal(again["updated_fitness"], frame["updated_fitness"])


def test_export_of_a_sweep_without_updates_uses_best_fitness(tmp_path, reference):
    quiet_run(toy_config(), tmp_path / "sweep")
    paper_files.export_landscape(tmp_path / "sweep", tmp_path / "raw.npy", tmp_path / "up.pkl")
    with open(tmp_path / "up.pkl", "rb") as f:
        exported = pickle.load(f)
    ids = reference["morphology_id"].tolist()
    assert exported == dict(zip(ids, reference["best_fitness"].tolist()))
    raw = np.load(tmp_path / "raw.npy", allow_pickle=True).item()
    np.testing.assert_array_equal(np.stack([raw[i] for i in reference["morphology_id"]]),
                                  fitness_matrix(reference).astype(np.float64))


def _write_raw(path, obj):
    np.save(path, obj, allow_pickle=True)
    return path


@pytest.mark.parametrize("payload, message", [
    (np.arange(5.0), "expected a pickled dict"),
    ({"93": [1.0, 2.0]}, "keys must be non-negative integer"),
    ({93: [1.0, 2.0], 94: [1.0]}, "id 94 .* of length 1, expected 2"),
    ({93: [1.0, 2.0], 94: "fast"}, "id 94 has str"),
    ({93: [[1.0], [2.0]]}, "id 93"),
    ({}, "empty"),
])
def test_malformed_raw_results_raise(tmp_path, payload, message):
    path = _write_raw(tmp_path / "raw_results.npy", payload)
    with pytest.raises(paper_files.MalformedFileError, match=message):
        paper_files.import_landscape(path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_malformed_files_raise(tmp_path):
    (tmp_path / "garbage.npy").write_bytes(b"\x00\x01 this is not numpy")
    with pytest.raises(paper_files.MalformedFileError, match="not a readable"):
        paper_files.import_landscape(tmp_path / "garbage.npy", tmp_path / "out")
    with pytest.raises(paper_files.MalformedFileError, match="no such file"):
        paper_files.import_landscape(tmp_path / "absent.npy", tmp_path / "out")
    with pytest.raises(paper_files.MalformedFileError, match="not viable"):
        paper_files.import_landscape(_write_raw(tmp_path / "nv.npy", {0: [1.0]}), tmp_path / "out")
    with pytest.raises(paper_files.MalformedFileError, match="out of range"):
        paper_files.import_landscape(_write_raw(tmp_path / "big.npy", {5**9: [1.0]}), tmp_path / "out")
    raw, updated = published_files(tmp_path)
    first = next(iter(updated))
    for name, bad in [("missing", dict(list(updated.items())[1:])), ("text", {**updated, first: "x"})]:
        with open(tmp_path / f"{name}.pkl", "wb") as f:
            pickle.dump(bad, f)
        with pytest.raises(paper_files.MalformedFileError, match="ids differ|values must be numbers"):
            paper_files.import_landscape(tmp_path / "raw_results.npy", tmp_path / name,
                                          tmp_path / f"{name}.pkl")
    paper_files.import_landscape(tmp_path / "raw_results.npy", tmp_path / "ok")
    with pytest.raises(LandscapeFileError, match="new directory"):
        paper_files.import_landscape(tmp_path / "raw_results.npy", tmp_path / "ok")
    with pytest.raises(SweepConfigError, match="kind"):
        quiet_run(SweepConfig(grid="3x3", limit=2), tmp_path / "ok")


def test_manifest_names_the_trainer_and_old_trainer_sweeps_are_refused(tmp_path, reference):
    import json

    quiet_run(toy_config(), tmp_path / "new")
    manifest = records.read_manifest(tmp_path / "new")
    assert manifest["trainer"] == {"name": "afpo-paper", "version": 2}
    frame = load_landscape(tmp_path / "new")
    assert fitness_matrix(frame).shape == (23, 4)       # one value per generation, initial included
    # a directory written by the previous trainer (no trainer entry) is refused, saying why
    old = dict(manifest)
    del old["trainer"]
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / records.MANIFEST).write_text(json.dumps(old))
    with pytest.raises(SweepConfigError, match="version 1.*new --out"):
        quiet_run(toy_config(), tmp_path / "old")
    with pytest.raises(LandscapeFileError, match="holds a sweep landscape"):
        raw, _ = published_files(tmp_path)
        paper_files.import_landscape(tmp_path / "raw_results.npy", tmp_path / "new")


def test_imported_paper_files_and_our_sweep_line_up_generation_for_generation(tmp_path):
    published_files(tmp_path)
    paper_files.import_landscape(tmp_path / "raw_results.npy", tmp_path / "imported")
    imported = fitness_matrix(load_landscape(tmp_path / "imported"))
    config = SweepConfig(grid="2x2", generations=imported.shape[1], pop_size=2, limit=1)
    assert config.trainer_config.episodes_per_morphology == 2 + (imported.shape[1] - 1) * 3
    quiet_run(config, tmp_path / "ours")
    assert fitness_matrix(load_landscape(tmp_path / "ours")).shape[1] == imported.shape[1] == 300


def test_landscape_verify_reevaluates_stored_controllers_in_a_fresh_process(tmp_path):
    config = SweepConfig(grid="2x2", generations=2, pop_size=2, limit=3, save_controllers=True)
    run_sweep(config, tmp_path, progress=False, log=lambda _: None, episodes_per_s=100.0)
    done = subprocess.run([sys.executable, "cli.py", "landscape", "verify", "--dir", str(tmp_path),
                           "--sample", "2"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    rows = [line.split() for line in done.stdout.splitlines() if line.strip()[:1].isdigit() and len(line.split()) == 4]
    assert len(rows) == 2
    stored = load_landscape(tmp_path).set_index("morphology_id")["best_fitness"]
    assert {int(r[0]) for r in rows} == set(stored.sort_values().index[-2:])
    for mid, before, after, diff in rows:
        assert float(before) == stored[int(mid)] and float(after) == float(before) and float(diff) == 0
    assert "2 controllers re-evaluated; largest |difference| 0" in done.stdout


def test_records_of_another_evaluator_version_are_refused_in_one_line(tmp_path):
    """A sweep of evaluator version 1 (manifests then named the evaluator without a version):
    resume and verify each say so in one line, naming both versions."""
    import json

    config = SweepConfig(grid="2x2", generations=2, pop_size=2, limit=2, save_controllers=True)
    run_sweep(config, tmp_path, progress=False, log=lambda _: None, episodes_per_s=100.0)
    manifest = records.read_manifest(tmp_path)
    assert manifest["evaluator"] == "voxtaichi.evaluate_mlp" and manifest["evaluator_version"] == 2
    del manifest["evaluator_version"]
    (tmp_path / records.MANIFEST).write_text(json.dumps(manifest))
    from evo.evaluators import EvaluatorVersionError
    with pytest.raises(EvaluatorVersionError, match="evaluator version 1 .*version 2"):
        run_sweep(config, tmp_path, progress=False, log=lambda _: None, episodes_per_s=100.0)
    done = subprocess.run([sys.executable, "cli.py", "landscape", "verify", "--dir", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "evaluator version 1" in errors[0], done.stderr
