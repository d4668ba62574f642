"""The command line: what it prints is checked against the library, errors are one line."""

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from evo.coopt import records as rec

ROOT = Path(__file__).resolve().parents[1]
NUMBER = r"[-+]?\d[\d,]*(?:\.\d+)?(?:e[-+]?\d+)?"


def _cli(*args, cwd=ROOT, timeout=600):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def _numbers(pattern: str, text: str) -> tuple[float, ...]:
    """The numbers captured by `pattern` (each {n} is a number) in text; fails if absent."""
    match = re.search(pattern.replace("{n}", f"({NUMBER})"), text)
    assert match, f"{pattern!r} not in {text!r}"
    return tuple(float(g.replace(",", "")) for g in match.groups())


def _one_line_error(result, *fragments):
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if "error" in line.lower()]
    assert len(lines) == 1, result.stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


def test_space_count():
    from voxtaichi.morphology import enumerate_viable

    result = _cli("space", "count", "--grid", "2x3")
    assert result.returncode == 0, result.stderr
    (count,) = _numbers(r"^{n} viable 2x3 morphologies", result.stdout)
    assert count == len(enumerate_viable((2, 3))) == 6640


def test_simulate_prints_the_library_fitness_and_distance_and_explains_them():
    import voxtaichi
    from voxtaichi.gaits import travelling_wave
    from voxtaichi.tasks.walker import walked_distance

    result = _cli("simulate", "--body", "3,3,3/3,0,3/3,0,3", "--steps", "50")
    assert result.returncode == 0, result.stderr
    fitness, distance, steps = _numbers(r"fitness {n}, distance {n} \({n} env steps, time limit\)",
                                        result.stdout)
    body = np.array([[3, 3, 3], [3, 0, 3], [3, 0, 3]])
    out = voxtaichi.rollout_open_loop(body[None], travelling_wave((3, 3), 10)[None], max_env_steps=50)
    assert fitness == round(float(out["fitness"][0]), 4) and steps == 50
    assert distance == round(float(walked_distance(out["positions"], out["env_steps"])[0]), 4)
    walked, penalty, repeat, n_ctrl, still = _numbers(
        r"fitness = distance walked {n} - control penalty {n} \({n} x {n} control steps\); "
        r"standing still scores {n}", result.stdout)
    assert (walked, penalty, repeat, n_ctrl, still) == (distance, 0.5, 0.05, 10, -0.5)
    assert abs(fitness - (walked - penalty)) <= 2e-4


def test_bad_body_is_one_clear_line():
    _one_line_error(_cli("simulate", "--body", "3,3,1/0,0,0/1,1,1"), "not 4-connected")


@pytest.mark.parametrize("args, fragment", [
    (("bench", "--sizes", "0"), "positive integers"),
    (("bench", "--sizes", "a"), "comma-separated integers"),
    (("bench", "--precisions", "f64,f16"), "precision must be one of"),
    (("sweep", "--grid", "2x2", "--sample", "200"), "exceeds the 112 selected ids"),
    (("sweep", "--grid", "6x6"), "invalid grid"),
    (("sweep", "--grid", "4x4"), "too many to enumerate"),
])
def test_bad_options_are_one_line_before_any_work(tmp_path, args, fragment):
    out = tmp_path / "out"
    result = _cli(*args, *(("--out", str(out)) if args[0] == "sweep" else ()), timeout=60)
    _one_line_error(result, fragment)
    assert not out.exists()


def test_sweep_refuses_a_file_or_a_foreign_directory_and_leaves_them_alone(tmp_path):
    target = tmp_path / "a-file"
    target.write_text("mine")
    _one_line_error(_cli("sweep", "--grid", "1x3", "--out", str(target)), "not a directory")
    assert target.read_text() == "mine"
    folder = tmp_path / "notes"
    folder.mkdir()
    (folder / "todo.txt").write_text("mine")
    _one_line_error(_cli("sweep", "--grid", "1x3", "--out", str(folder)), "holds no landscape")
    assert [p.name for p in folder.iterdir()] == ["todo.txt"]


def test_sweep_of_one_generation_and_sample_zero_means_every_id(tmp_path):
    from evo.landscape.records import fitness_matrix, load_landscape
    from voxtaichi.morphology import enumerate_viable

    # one generation = the initial population only: a one-value curve
    result = _cli("sweep", "--grid", "1x3", "--generations", "1", "--pop", "2", "--sample", "0",
                  "--out", str(tmp_path / "g1"))
    assert result.returncode == 0, result.stderr
    frame = load_landscape(tmp_path / "g1")
    assert frame.morphology_id.tolist() == enumerate_viable((1, 3)).tolist()
    assert fitness_matrix(frame).shape == (8, 1)
    np.testing.assert_array_equal(fitness_matrix(frame)[:, 0], frame.best_fitness.astype(np.float32))
    assert _cli("sweep", "--generations", "0", "--out", str(tmp_path / "g0")).returncode != 0
    assert not (tmp_path / "g0").exists()


def test_failed_sweep_leaves_no_directory(tmp_path):
    import shutil
    if shutil.which("nvidia-smi"):
        pytest.skip("a CUDA GPU may be present")
    out = tmp_path / "never"
    _one_line_error(_cli("sweep", "--grid", "1x3", "--arch", "cuda", "--out", str(out)),
                    "not available")
    assert not out.exists()


@pytest.mark.parametrize("job", ["sweep", "coopt afpo"])
def test_ctrl_c_stops_a_run_and_says_how_to_resume(tmp_path, job):
    out = tmp_path / "stopped"
    args = (["sweep", "--grid", "2x2", "--generations", "20", "--pop", "4", "--batch-size", "8",
             "--chunk-size", "8", "--out", str(out)] if job == "sweep" else
            ["coopt", "afpo", "--grid", "2x2", "--runs", "2", "--generations", "200",
             "--checkpoint-every", "1", "--out", str(out)])
    proc = subprocess.Popen([sys.executable, str(ROOT / "cli.py"), *args], cwd=ROOT, text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    seen = ""
    while f"{job} 2x2 into" not in seen:             # training has started
        line = proc.stderr.readline()
        assert line, seen
        seen += line
    time.sleep(2)
    deadline = time.time() + 300
    while job != "sweep" and not (out / "checkpoint.npz").exists() and time.time() < deadline:
        time.sleep(0.5)                             # a generation stored before the stop
    proc.send_signal(signal.SIGINT)
    err = seen + proc.stderr.read()
    assert proc.wait(timeout=120) == 130
    assert "Traceback" not in err
    assert "Resume with the same command" in err and "cli.py " + " ".join(args) in err
    if job == "sweep":
        (kept,) = _numbers(r"sweep stopped: {n} finished chunk file\(s\) kept in", err)
        assert kept == len(list(out.glob("part-*.parquet")))
    else:  # a chunk per generation: the one line names the last stored generation
        (last,) = _numbers(r"coopt afpo stopped: generations 0..{n} of every run stored", err)
        # (a stop between a chunk and its checkpoint leaves one more chunk, recomputed on resume)
        assert rec.stored_generations(out) in (last + 1, last + 2), err
        (resume,) = _numbers(r"rerun the same command to resume from generation {n}", err)
        assert resume == last + 1, err           # the checkpoint's generation, not the running one


def test_help_is_plain_text_listing_the_allowed_values():
    top = _cli("--help")
    assert top.returncode == 0 and "<bool>" not in top.stdout
    for command in ("simulate", "sweep", "render", "screen"):
        text = _cli(command, "--help").stdout
        assert "<bool>" not in text and "--precision <f64|f32>" in text, text
        assert "cpu|cuda|vulkan|metal|gpu" in text
    sweep = _cli("sweep", "--help").stdout
    assert "a different configuration on the same directory is refused" in " ".join(sweep.split())
    assert "<local|ray>" in sweep


def test_landscape_best_ranks_by_the_updated_fitness_where_there_is_one(tmp_path):
    from evo.landscape import records
    from voxtaichi.morphology import bodies_from_ids, count_materials, enumerate_viable
    ids = enumerate_viable("2x2")[:4]
    counts = count_materials(bodies_from_ids(ids, "2x2"))
    fitness = np.array([-1.0, -2.0, -3.0, -2.0])
    for name, updated in (("swept", None), ("updated", np.array([-1.0, -0.5, -3.0, -0.5]))):
        table = records.landscape_table(
            morphology_ids=ids, grid="2x2", n_active=counts["n_active"], n_passive=counts["n_passive"],
            best_fitness=fitness, fitness_per_generation=np.zeros((4, 2)), seed=0,
            updated_fitness=updated)
        (tmp_path / name).mkdir()
        records.write_manifest(tmp_path / name, {"kind": "sweep", "grid": "2x2", "n_morphologies": 4})
        records.write_table_atomic(table, tmp_path / name / records.chunk_name(0, 4))
    swept = _cli("landscape", "best", "--dir", str(tmp_path / "swept"), "--n", "3", "--ids-only")
    updated = _cli("landscape", "best", "--dir", str(tmp_path / "updated"), "--n", "3", "--ids-only")
    assert swept.stdout.split() == [str(i) for i in ids[[0, 1, 3]]]  # ties keep id order
    assert updated.stdout.split() == [str(i) for i in ids[[1, 3, 0]]]
    _one_line_error(_cli("landscape", "best", "--dir", str(tmp_path / "none")), "no such landscape")


def test_bad_id_lists_and_controller_files_are_one_line(tmp_path):
    ids = tmp_path / "ids.txt"
    ids.write_text("17\n1.5\n")
    _one_line_error(_cli("sweep", "--grid", "2x2", "--ids", str(ids), "--out", str(tmp_path / "o"),
                         timeout=60), "ids.txt", "not a non-negative integer")
    weights = tmp_path / "walker.npy"
    weights.write_bytes(b"\x89PNG\r\n\x1a\n")
    _one_line_error(_cli("render", "--weights", str(weights), "--out", str(tmp_path / "w.gif"),
                         timeout=120), "walker.npy", "not a controller's weights")
    assert not (tmp_path / "o").exists() and not (tmp_path / "w.gif").exists()
