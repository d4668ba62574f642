"""evo.store.locking: one writer per output directory, with real processes."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from evo.store import locking

ROOT = Path(__file__).resolve().parent.parent
TESTS_DIR = ROOT / "tests"

# long enough (23 bodies x 40 generations of 20 ms) that a loaded machine cannot finish it
# before the second writer has started
SWEEP = textwrap.dedent(f"""
    import sys
    sys.path[:0] = [{str(ROOT)!r}, {str(TESTS_DIR)!r}]
    from test_sweep import slow_toy_evaluate, toy_config
    from evo.landscape.sweep import run_sweep
    run_sweep(toy_config(batch_size=2, chunk_size=2, generations=40), sys.argv[1],
              evaluate=slow_toy_evaluate, progress=False, episodes_per_s=1000.0)
""")


def _start(out):
    return subprocess.Popen([sys.executable, "-c", SWEEP, str(out)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait_for_holder(proc, out):
    deadline = time.monotonic() + 120
    while not (out / locking.HOLDER).exists():
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline
        time.sleep(0.01)
    return json.loads((out / locking.HOLDER).read_text())


def test_second_writer_is_refused_naming_the_holder_and_a_killed_holder_is_taken_over(tmp_path):
    out = tmp_path / "sweep"
    first = _start(out)
    holder = _wait_for_holder(first, out)
    assert holder["pid"] == first.pid and holder["job"] == "sweep"
    second = subprocess.run([sys.executable, "-c", SWEEP, str(out)], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert second.returncode != 0
    assert f"is being written by pid {first.pid}" in second.stderr
    assert "--executor ray" in second.stderr
    assert first.poll() is None                                 # the first run goes on
    os.kill(first.pid, signal.SIGKILL)
    first.wait()
    resumed = subprocess.run([sys.executable, "-c", SWEEP, str(out)], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"taking over {out} from pid {first.pid}" in resumed.stderr
    assert not (out / locking.HOLDER).exists()                  # released at the end


def test_lock_is_released_after_an_error_inside(tmp_path):
    with pytest.raises(KeyError):
        with locking.hold_directory(tmp_path, "test"):
            raise KeyError("boom")
    with locking.hold_directory(tmp_path, "test", log=pytest.fail):  # no takeover notice
        pass


def test_a_coopt_run_refuses_a_directory_another_process_holds(tmp_path):
    from evo.coopt import driver as coopt_driver
    from evo.coopt.algorithms import CooptConfig

    out = tmp_path / "coopt"
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from evo.store import locking
        with locking.hold_directory({str(out)!r}, "coopt afpo"):
            print("held", flush=True)
            time.sleep(120)
    """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        config = CooptConfig(algorithm="afpo", grid="2x2", n_runs=1, generations=1, pop_size=2)
        with pytest.raises(locking.DirectoryLockedError, match=f"pid {holder.pid}"):
            coopt_driver.run_coopt(config, out, progress=False, log=lambda _: None,
                                   episodes_per_s=1.0)
    finally:
        holder.kill()
        holder.wait()
