"""evo.coopt.driver and evo.coopt.records: records that replay, determinism, resume, errors, CLI."""

import json
import os
import random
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
from evo.coopt import records as rec
from evo.coopt.algorithms import CooptConfig, CooptConfigError
from evo.coopt.driver import estimate_cost, run_coopt
from evo.landscape.sweep import SweepConfig, run_sweep
from evo.selection import coopt_select, map_elites_select, selected_mask
from test_sweep import DISK_FULL, READ_ONLY, failing_writes, toy_evaluate
from voxtaichi.morphology import bodies_from_ids, enumerate_viable

TESTS_DIR = Path(__file__).resolve().parent
ROOT = TESTS_DIR.parent
BODY = int(enumerate_viable("2x2")[7])
SMALL = dict(grid="2x2", n_runs=4, generations=13, checkpoint_every=5)


def slow_toy_evaluate(bodies, weights, precision="f64", arch="cpu"):
    """toy_evaluate with a pause per call, so a subprocess can be killed midway."""
    time.sleep(0.05)
    return toy_evaluate(bodies, weights, precision, arch)


def small_config(algorithm, landscape=None, **overrides):
    extra = {"control-only": dict(morphology=BODY), "morph-only": dict(landscape=landscape)}
    return CooptConfig(algorithm, **{**SMALL, **extra.get(algorithm, {}), **overrides})


def quiet(config, out, **kwargs):
    lines = []
    kwargs.setdefault("evaluate", toy_evaluate)
    kwargs.setdefault("episodes_per_s", 1e4)
    summary = run_coopt(config, out, progress=False, log=lines.append, **kwargs)
    return summary, lines


@pytest.fixture(scope="module")
def landscape(tmp_path_factory):
    """A full 2x2 landscape written by the sweep (toy evaluator), with updated values added."""
    out = tmp_path_factory.mktemp("landscape")
    run_sweep(SweepConfig(grid="2x2", generations=1, pop_size=2, batch_size=112), out,
              evaluate=toy_evaluate, progress=False, episodes_per_s=1e4, log=lambda m: None)
    return out


@pytest.fixture(scope="module")
def outputs(tmp_path_factory, landscape):
    """Each algorithm's records on 2x2 (4 runs, 13 generations, chunks of 5 generations)."""
    dirs = {}
    for algorithm in ("afpo", "mip", "map-elites", "morph-only", "control-only"):
        dirs[algorithm] = tmp_path_factory.mktemp(algorithm)
        quiet(small_config(algorithm, landscape), dirs[algorithm])
    return dirs


def tables(directory):
    """Every record table of a directory, for exact comparisons."""
    return {"pool": rec.load_pool(directory), "champions": rec.load_champions(directory),
            "body_best": rec.load_body_best(directory)}


def assert_same_records(a, b, runs=None):
    for name in ("pool", "champions", "body_best"):
        x, y = a[name], b[name]
        if runs is not None:
            x, y = x[x["run"].isin(runs)], y[y["run"].isin(runs)]
        x, y = x.reset_index(drop=True), y.reset_index(drop=True)
        if name == "champions":
            for u, v in zip(x.pop("weights"), y.pop("weights")):
                np.testing.assert_array_equal(u, v)
        pd.testing.assert_frame_equal(x, y)


# --- the records --------------------------------------------------------------------------------

@pytest.mark.parametrize("algorithm", ["afpo", "mip", "map-elites", "morph-only", "control-only"])
def test_pool_table_replays_every_selection_and_lineage(outputs, algorithm):
    manifest = rec.read_coopt_manifest(outputs[algorithm])
    pop, n_cells = manifest["config"]["pop_size"], manifest["n_cells"]
    pool = rec.load_pool(outputs[algorithm])
    assert list(pool.columns) == list(rec.POOL_COLUMNS) and pool.attrs["generations"] == 13
    assert set(pool["algorithm"]) == {algorithm} and sorted(set(pool["run"])) == [0, 1, 2, 3]
    one = rec.load_pool(outputs[algorithm], runs=[2], columns=["uid", "fitness"])
    np.testing.assert_array_equal(one.to_numpy(), pool[pool.run == 2][["uid", "fitness"]].to_numpy())
    new = rec.new_member_mask(pool)
    for (run, generation), rows in pool.groupby(["run", "generation"]):
        np.testing.assert_array_equal(rows["slot"], np.arange(len(rows)))
        n_incumbents = int((~new[rows.index]).sum())
        assert not new[rows.index[:n_incumbents]].any() and new[rows.index[n_incumbents:]].all()
        if algorithm == "map-elites":
            occupant = map_elites_select(rows["cell"], rows["fitness"], n_cells, n_incumbents)
            replay = selected_mask(occupant, len(rows))
        else:
            replay = selected_mask(coopt_select(rows["fitness"], rows["age"], pop), len(rows))
        np.testing.assert_array_equal(replay, rows["selected"].to_numpy())
        if generation == 0:
            assert (rows["mutation"] == "initial").all() and (rows["parent_uid"] == -1).all()
            continue
        previous = pool[(pool.run == run) & (pool.generation == generation - 1)]
        survivors = previous[previous.selected]
        incumbents = rows.iloc[:n_incumbents]
        if algorithm == "map-elites":
            survivors = survivors.sort_values("cell")
        else:
            order = coopt_select(previous["fitness"], previous["age"], pop)  # population order
            survivors = previous.iloc[order]
        np.testing.assert_array_equal(incumbents["uid"], survivors["uid"])
        grown = incumbents["age"].to_numpy() == survivors["age"].to_numpy() + 1
        assert grown.all()
        kids = rows.iloc[n_incumbents:]
        offspring, randoms = kids[kids.mutation != "random"], kids[kids.mutation == "random"]
        assert len(randoms) == 1 and (randoms["parent_uid"] == -1).all() and (randoms["age"] == 0).all()
        np.testing.assert_array_equal(offspring["parent_uid"], incumbents["uid"])  # parent order
        parent = incumbents.set_index("uid").loc[offspring["parent_uid"]]
        body = offspring["mutation"].to_numpy() == "body"
        changed = (bodies_from_ids(offspring["body_id"], "2x2")
                   != bodies_from_ids(parent["body_id"], "2x2")).sum(axis=(1, 2))
        np.testing.assert_array_equal(changed, np.where(body, 1, 0))
        inherited = np.where(body & (algorithm == "mip"), 0, parent["age"])
        np.testing.assert_array_equal(offspring["age"], inherited)
    uids = pool[new].groupby("run")["uid"].apply(lambda u: np.array_equal(u, np.arange(len(u))))
    assert uids.all()                                       # a per-run counter in creation order


def test_champions_and_body_bests_agree_with_the_pool(outputs):
    for algorithm, directory in outputs.items():
        pool, champions = rec.load_pool(directory), rec.load_champions(directory)
        last = pool[(pool.generation == 12) & pool.selected]
        best = last.groupby("run")["fitness"].max()
        np.testing.assert_array_equal(champions["fitness"], best.to_numpy())
        individuals = pool.drop_duplicates(["run", "uid"]).set_index(["run", "uid"])
        row = individuals.loc[list(zip(champions.run, champions.uid))]
        np.testing.assert_array_equal(row["body_id"], champions["body_id"])
        assert {len(w) for w in champions["weights"]} == {0 if algorithm == "morph-only" else 804}
        expected = pool.groupby(["run", "body_id"], as_index=False)["fitness"].max()
        got = rec.load_body_best(directory)
        assert list(got.columns) == ["run", "body_id", "best_fitness"]
        np.testing.assert_array_equal(got[["run", "body_id"]], expected[["run", "body_id"]])
        np.testing.assert_array_equal(got["best_fitness"], expected["fitness"])


def test_manifest_describes_the_invocation(outputs, landscape):
    manifest = rec.read_coopt_manifest(outputs["morph-only"])
    assert manifest["kind"] == "coopt" and manifest["format_version"] == rec.FORMAT_VERSION
    assert manifest["algorithm"] == "morph-only" and manifest["complete"] is True
    assert manifest["config"]["seed"] == 0 and manifest["config"]["pop_size"] == 10
    assert manifest["runs"] == [0, 1, 2, 3] and manifest["landscape"]["column"] == "best_fitness"
    assert manifest["pool_columns"] == list(rec.POOL_COLUMNS)
    # the landscape is named relative to the records: no machine's absolute path
    path = manifest["landscape"]["path"]
    assert not Path(path).is_absolute()
    assert (outputs["morph-only"] / path).resolve() == Path(landscape).resolve()


def test_morph_only_fitness_is_the_landscape_value(outputs, landscape):
    from evo.landscape.records import load_landscape
    table = load_landscape(landscape, columns=["morphology_id", "best_fitness"])
    lookup = dict(zip(table.morphology_id, table.best_fitness))
    pool = rec.load_pool(outputs["morph-only"])
    np.testing.assert_array_equal(pool["fitness"], [lookup[b] for b in pool["body_id"]])
    assert set(pool["mutation"]) == {"initial", "random", "body"}
    with pytest.raises(CooptConfigError, match="no updated fitness"):
        quiet(small_config("morph-only", landscape, updated=True), landscape.parent / "u")
    partial = landscape.parent / "partial"
    run_sweep(SweepConfig(grid="2x2", generations=1, pop_size=2, limit=10), partial,
              evaluate=toy_evaluate, progress=False, episodes_per_s=1e4, log=lambda m: None)
    with pytest.raises(CooptConfigError, match="lacks 102 viable 2x2 bodies"):
        quiet(small_config("morph-only", partial), landscape.parent / "p")
    assert not (landscape.parent / "p").exists()


# --- determinism --------------------------------------------------------------------------------

def test_run_ids_give_the_rows_of_those_runs(outputs, tmp_path):
    quiet(small_config("mip", n_runs=None, run_ids=(1, 3), checkpoint_every=4), tmp_path)
    assert sorted(set(rec.load_pool(tmp_path)["run"])) == [1, 3]
    assert_same_records(tables(tmp_path), tables(outputs["mip"]), runs=[1, 3])


def test_ray_executor_matches_local(outputs, tmp_path):
    pytest.importorskip("ray")
    summary, _ = quiet(small_config("map-elites"), tmp_path, executor="ray", num_cpus=2, workers=3)
    assert summary.n_generations_run == 13
    assert_same_records(tables(tmp_path), tables(outputs["map-elites"]))


@pytest.mark.parametrize("overrides, seconds, first_checkpoint", [(dict(checkpoint_every=2), 300.0, 2),
                                                                  (dict(checkpoint_every=100), 1e-9, 1)])
def test_resume_after_sigkill_gives_identical_records(outputs, tmp_path, overrides, seconds, first_checkpoint):
    # the second: only time-based checkpoints (one per generation, the first after generation 0),
    # none by generation count; first_checkpoint: generations stored when the first one is written
    script = textwrap.dedent(f"""
        import sys
        sys.path[:0] = [{str(ROOT)!r}, {str(TESTS_DIR)!r}]
        from test_coopt_driver import slow_toy_evaluate, small_config
        from evo.coopt.driver import run_coopt
        run_coopt(small_config("afpo", **{overrides!r}), sys.argv[1], evaluate=slow_toy_evaluate,
                  progress=False, episodes_per_s=1e4, checkpoint_seconds={seconds!r})
    """)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", script, str(out)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not (out / rec.CHECKPOINT).exists():
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline
        time.sleep(0.01)
    time.sleep(random.Random().uniform(0, 0.2))       # a random moment after the first checkpoint
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not rec.read_coopt_manifest(out)["complete"]
    stored = rec.stored_generations(out)
    assert first_checkpoint <= stored < 13                     # killed midway
    resumed = subprocess.run([sys.executable, "-c", script, str(out)], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming at generation" in resumed.stderr
    assert not list(out.glob("*.tmp-*"))
    assert_same_records(tables(out), tables(outputs["afpo"]))
    whole = tmp_path / "whole"
    quiet(small_config("afpo", **overrides), whole, checkpoint_seconds=seconds)  # the same files
    for name in sorted(p.name for p in whole.glob("*.parquet")):
        assert pq.read_table(out / name).equals(pq.read_table(whole / name)), name


def test_resuming_from_any_checkpoint_with_another_interval(outputs, tmp_path):
    quiet(small_config("map-elites", generations=8), tmp_path)    # stop at 7 ...
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["config"]["generations"] = 13                         # ... as if killed there
    manifest["complete"] = False
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    (tmp_path / rec.CHAMPIONS).unlink()
    summary, lines = quiet(small_config("map-elites", checkpoint_every=3), tmp_path)
    assert summary.first_generation == 8 and "resuming at generation 8" in lines[0]
    assert_same_records(tables(tmp_path), tables(outputs["map-elites"]))


@pytest.mark.parametrize("pattern, k, error", [("^pool-", 2, DISK_FULL), ("^checkpoint", 2, READ_ONLY),
                                               ("^champions", 1, DISK_FULL), ("^manifest", 2, READ_ONLY)])
def test_a_failing_write_stops_the_run_and_a_rerun_completes_it(outputs, tmp_path, monkeypatch,
                                                                pattern, k, error):
    seen = failing_writes(monkeypatch, pattern, k, error)
    with pytest.raises(store.RecordWriteError, match=f"{error.strerror}.*rerun the same command") as raised:
        quiet(small_config("afpo"), tmp_path)
    assert f"could not write {seen[-1]}: " in str(raised.value)
    assert not list(tmp_path.glob("*.tmp-*")) and not rec.read_coopt_manifest(tmp_path)["complete"]
    stored = rec.pool_chunks(tmp_path)
    for lo, hi, path in stored:                                # every earlier chunk is intact
        whole = pq.read_table(outputs["afpo"] / rec.pool_chunk_name(lo, hi))
        assert pq.read_table(path).equals(whole), path
    monkeypatch.undo()
    summary, _ = quiet(small_config("afpo"), tmp_path)
    assert_same_records(tables(tmp_path), tables(outputs["afpo"]))


def test_time_based_checkpoints_change_no_record(outputs, tmp_path):
    summary, _ = quiet(small_config("mip"), tmp_path, checkpoint_seconds=1e-9)
    assert len(rec.pool_chunks(tmp_path)) == 13                # one chunk per generation
    assert_same_records(tables(tmp_path), tables(outputs["mip"]))


def test_a_lost_checkpoint_recomputes_into_the_stored_chunks_whatever_wrote_them(outputs, tmp_path):
    quiet(small_config("mip", generations=8), tmp_path, checkpoint_seconds=1e-9)  # chunks of 1
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["config"]["generations"], manifest["complete"] = 13, False  # as if killed at 7
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    (tmp_path / rec.CHECKPOINT).unlink()
    (tmp_path / rec.pool_chunk_name(3, 4)).unlink()                     # and one chunk lost
    quiet(small_config("mip"), tmp_path)                                # checkpoint_every 5
    spans = [(lo, hi) for lo, hi, _ in rec.pool_chunks(tmp_path)]
    assert spans == [(g, g + 1) for g in range(8)] + [(8, 10), (10, 13)]
    assert_same_records(tables(tmp_path), tables(outputs["mip"]))


@pytest.mark.parametrize("algorithm", ["afpo", "control-only"])
def test_extend_runs_stored_runs_on_to_the_records_of_a_longer_invocation(outputs, landscape,
                                                                          tmp_path, monkeypatch,
                                                                          algorithm):
    quiet(small_config(algorithm, landscape, generations=8), tmp_path)
    with pytest.raises(CooptConfigError, match=r"generations: stored 8, requested 13.*--extend"):
        quiet(small_config(algorithm, landscape), tmp_path)
    failing_writes(monkeypatch, "^pool-", 1, DISK_FULL)      # the extension stops midway ...
    with pytest.raises(store.RecordWriteError):
        quiet(small_config(algorithm, landscape), tmp_path, extend=True)
    monkeypatch.undo()
    summary, lines = quiet(small_config(algorithm, landscape), tmp_path)  # ... and resumes
    assert summary.first_generation == 8 and "resuming at generation 8" in lines[0]
    assert_same_records(tables(tmp_path), tables(outputs[algorithm]))
    manifest = rec.read_coopt_manifest(tmp_path)
    assert manifest["complete"] and manifest["config"]["generations"] == 13
    assert manifest["extended_from"] == [8]
    with pytest.raises(CooptConfigError, match="only lengthens runs, not to 8"):
        quiet(small_config(algorithm, landscape, generations=8), tmp_path, extend=True)


def test_format_1_records_read_with_generations_counting_the_initial_population(outputs, tmp_path):
    """Format 1 counted ``generations`` after the initial one; its records read as format 2's
    (and a finished one is not rerun)."""
    import json
    import shutil

    shutil.copytree(outputs["afpo"], tmp_path / "old")
    path = tmp_path / "old" / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["config"]["generations"] -= 1
    path.write_text(json.dumps({**manifest, "format_version": 1, "extended_from": [4]}))
    read = rec.read_coopt_manifest(tmp_path / "old")
    assert read["format_version"] == 2 and read["config"]["generations"] == 13
    assert read["extended_from"] == [5]
    summary, lines = quiet(small_config("afpo"), tmp_path / "old")
    assert summary.n_generations_run == 0 and "nothing to do" in lines[0]


# --- errors -------------------------------------------------------------------------------------

def test_a_finished_invocation_is_not_rerun(outputs):
    summary, lines = quiet(small_config("afpo"), outputs["afpo"])
    assert summary.n_generations_run == 0 and "nothing to do" in lines[0]


def test_another_configuration_is_refused_naming_the_fields(outputs):
    with pytest.raises(CooptConfigError, match=r"seed: stored 0, requested 1.*"):
        quiet(small_config("afpo", seed=1), outputs["afpo"])
    with pytest.raises(CooptConfigError, match="algorithm: stored 'afpo', requested 'mip'"):
        quiet(small_config("mip"), outputs["afpo"])
    with pytest.raises(CooptConfigError, match="runs: stored"):
        quiet(small_config("afpo", n_runs=2), outputs["afpo"])


def test_foreign_or_corrupt_files_get_clear_errors(outputs, tmp_path, landscape):
    with pytest.raises(rec.CooptFileError, match="not a voxtaichi-coopt manifest.*new --out"):
        quiet(small_config("afpo"), landscape)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(rec.CooptFileError, match="not empty and holds no co-optimization"):
        quiet(small_config("afpo"), tmp_path / "other")
    with pytest.raises(rec.CooptFileError, match="not a voxtaichi-coopt manifest"):
        rec.load_pool(landscape)
    with pytest.raises(rec.CooptFileError, match="no such"):
        rec.load_pool(tmp_path / "missing")
    (tmp_path / "file").write_text("x")
    with pytest.raises(rec.CooptFileError, match="is not a directory"):
        quiet(small_config("afpo"), tmp_path / "file")
    copy = tmp_path / "copy"
    copy.mkdir()
    for path in outputs["afpo"].iterdir():
        (copy / path.name).write_bytes(path.read_bytes())
    victim = copy / rec.pool_chunk_name(5, 10)
    victim.write_bytes(b"not parquet")
    with pytest.raises(rec.CooptFileError, match=victim.name):
        rec.load_pool(copy)
    pq.write_table(pa.table({"x": [1]}), victim)
    with pytest.raises(rec.CooptFileError, match="not a pool chunk"):
        rec.load_pool(copy)
    victim.unlink()
    with pytest.raises(rec.CooptFileError, match="generations 5..9 are missing"):
        rec.load_pool(copy)
    (copy / rec.CHECKPOINT).write_bytes(b"garbage")
    manifest = rec.read_coopt_manifest(copy)
    (copy / "manifest.json").write_text(json.dumps({**manifest, "complete": False}))
    with pytest.raises(rec.CooptFileError, match="checkpoint.npz: not an array archive"):
        quiet(small_config("afpo"), copy)
    with pytest.raises(rec.CooptFileError, match="not finished"):
        rec.load_champions(copy)


def test_cost_of_the_papers_budget():
    afpo = estimate_cost(CooptConfig("afpo"), episodes_per_s=1000.0)
    assert afpo.episodes == 100 * (20 + 9_999 * 21) and afpo.env_steps == afpo.episodes * 500
    assert "20,999,900 episodes" in afpo.describe() and "5.8 h" in afpo.describe()
    me = estimate_cost(CooptConfig("map-elites"))
    assert me.upper_bound and me.episodes == 100 * (20 + 9_999 * 29)
    morph = estimate_cost(CooptConfig("morph-only", landscape="x"))
    assert morph.env_steps == 0 and "no simulation" in morph.describe()
    resumed = estimate_cost(CooptConfig("afpo"), first_generation=5_000)
    assert resumed.episodes == 100 * 5_000 * 21


# --- command line and the real simulator --------------------------------------------------------

def _cli(*args):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), "coopt", *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)


def test_cli_morph_only_and_one_line_errors(landscape, tmp_path):
    out = tmp_path / "morph"
    result = _cli("morph-only", "--landscape", str(landscape), "--grid", "2x2", "--runs", "3",
                  "--generations", "21", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "3 runs x 21 generations" in result.stderr and "coopt done" in result.stderr
    pool = rec.load_pool(out)
    assert len(pool) == 3 * (10 + 20 * 21)
    from typer.testing import CliRunner
    sys.path.insert(0, str(ROOT))
    import cli
    longer = ["coopt", "morph-only", "--landscape", str(landscape), "--grid", "2x2", "--runs", "3",
              "--generations", "31", "--out", str(out)]
    refused = CliRunner().invoke(cli.app, longer)
    assert refused.exit_code == 2 and "--extend" in refused.stderr
    extended = CliRunner().invoke(cli.app, [*longer, "--extend"])
    assert extended.exit_code == 0, extended.stderr
    assert len(rec.load_pool(out)) == 3 * (10 + 30 * 21)
    for args, message in [
        (("afpo", "--grid", "2x2", "--runs", "0"), "--runs must be >= 1"),
        (("mip", "--run-ids", "1,x"), "--run-ids must be"),
        (("control-only", "--morphology", "1", "--grid", "2x2"), "not a viable body"),
        (("map-elites", "--grid", "6x6"), "--grid"),
        (("afpo", "--executor", "dask", "--grid", "2x2", "--out", str(tmp_path / "d")), "--executor"),
        (("morph-only", "--landscape", str(tmp_path / "none")), "no such landscape"),
    ]:
        bad = CliRunner().invoke(cli.app, ["coopt", *args])   # in process: no start-up cost
        assert bad.exit_code == 2, (args, bad.stderr)
        lines = bad.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], bad.stderr
        assert isinstance(bad.exception, SystemExit)            # no other exception escaped
    assert not (tmp_path / "d").exists()


def test_real_simulator_champions_reevaluate_bit_for_bit(tmp_path):
    import voxtaichi
    config = CooptConfig("afpo", grid="2x2", n_runs=2, generations=3, pop_size=3)
    summary, _ = quiet(config, tmp_path, evaluate=None, episodes_per_s=None)
    assert summary.env_steps > 0
    champions = rec.load_champions(tmp_path)
    bodies = bodies_from_ids(np.repeat(champions["body_id"], 3), "2x2")
    weights = np.repeat(np.stack(champions["weights"]), 3, axis=0)
    again = voxtaichi.evaluate_mlp(bodies[::-1].copy(), weights[::-1].copy())["fitness"][::-1]
    np.testing.assert_array_equal(again, np.repeat(champions["fitness"], 3))


def test_cli_reports_a_read_only_directory_in_one_line(landscape, tmp_path, monkeypatch):
    from typer.testing import CliRunner
    sys.path.insert(0, str(ROOT))
    import cli

    args = ["coopt", "morph-only", "--landscape", str(landscape), "--grid", "2x2", "--runs", "2",
            "--generations", "13", "--checkpoint-every", "5"]
    write_atomically = store.atomic_replace
    failing_writes(monkeypatch, "^pool-", 2, READ_ONLY)
    bad = CliRunner().invoke(cli.app, [*args, "--out", str(tmp_path / "a")])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    last = bad.stderr.strip().splitlines()[-1]
    assert last.startswith(f"error: could not write {tmp_path / 'a' / rec.pool_chunk_name(5, 10)}: "
                           "Permission denied (EACCES). Every file written before is intact")
    monkeypatch.setattr(store, "atomic_replace", write_atomically)   # write access restored
    for out in ("a", "b"):
        assert CliRunner().invoke(cli.app, [*args, "--out", str(tmp_path / out)]).exit_code == 0
    assert_same_records(tables(tmp_path / "a"), tables(tmp_path / "b"))


def test_records_of_another_evaluator_version_are_not_resumed(tmp_path):
    """A run recorded by evaluator version 1 (no version in its manifest) is refused in one line."""
    import json

    from evo.evaluators import EvaluatorVersionError

    config = small_config("afpo", generations=2, n_runs=1)
    quiet(config, tmp_path, evaluate=None)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["evaluator_version"] == 2
    del manifest["evaluator_version"]
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(EvaluatorVersionError, match="evaluator version 1 .*version 2"):
        quiet(config, tmp_path, evaluate=None)
