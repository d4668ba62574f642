"""evo.status and `cli.py status`: how far stopped, running and finished jobs have got."""

import dataclasses
import json
import os

import pytest

from evo import status
from evo.coopt.algorithms import CooptConfig
from evo.coopt.driver import run_coopt
from evo.landscape.sweep import SweepConfig, run_sweep
from evo.store import RecordFileError, locking
from test_cli import _cli, _one_line_error
from test_sweep import toy_evaluate


class StoppingToy:
    """toy_evaluate that stops the job (as Ctrl-C does) at call number ``calls + 1`` (None:
    never); one evaluator name for the run and its resumption."""

    def __init__(self, calls=None):
        self.calls, self.made = calls, 0

    def __call__(self, *args, **kwargs):
        if self.made == self.calls:
            raise KeyboardInterrupt
        self.made += 1
        return toy_evaluate(*args, **kwargs)


SWEEP = SweepConfig(grid="2x2", generations=4, pop_size=3, batch_size=4, chunk_size=4, limit=10)
COOPT = CooptConfig("afpo", grid="2x2", n_runs=2, generations=9, checkpoint_every=3)


def sweep(out, evaluate=None, **kwargs):
    return run_sweep(SWEEP, out, evaluate=evaluate or StoppingToy(), progress=False, episodes_per_s=1e4,
                     log=lambda m: None, **kwargs)


def coopt(out, evaluate=None):
    return run_coopt(COOPT, out, evaluate=evaluate or StoppingToy(), progress=False, episodes_per_s=1e4,
                     log=lambda m: None, checkpoint_seconds=0)


def test_a_stopped_sweep_says_what_is_stored_and_where_it_goes_on(tmp_path):
    # batches of 4 bodies x 4 generations, one evaluation a generation: the 7th call is the
    # second batch's third generation, after a checkpoint at each generation
    with pytest.raises(KeyboardInterrupt):
        sweep(tmp_path, StoppingToy(6), checkpoint_seconds=1e-9)
    found = status.job_status(tmp_path)
    assert (found.kind, found.complete, found.writer) == ("sweep", False, None)
    assert "4 of 10 morphologies stored; 4 in progress, checkpointed at generation 2" in found.progress
    sweep(tmp_path)
    found = status.job_status(tmp_path)
    assert found.complete and "10 of 10 morphologies stored" in found.progress
    assert "in progress" not in found.progress


def test_a_stopped_coopt_says_its_stored_generations_and_checkpoint(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        coopt(tmp_path, StoppingToy(5))   # generation 5's evaluation: 0..2 and a checkpoint stored
    found = status.job_status(tmp_path)
    assert (found.kind, found.complete) == ("coopt", False)
    assert found.progress == ("coopt afpo 2x2 (2 runs x 9 generations): generations 0..2 stored, "
                              "checkpoint at generation 3")
    coopt(tmp_path)
    found = status.job_status(tmp_path)
    assert found.complete and "generations 0..8 stored" in found.progress


def test_a_budgeted_coopt_says_its_episodes_spent(tmp_path):
    config = dataclasses.replace(COOPT, budget_episodes=20 + 21 * 5)   # generations 0..5
    with pytest.raises(KeyboardInterrupt):
        run_coopt(config, tmp_path, evaluate=StoppingToy(5), progress=False,
                  episodes_per_s=1e4, log=lambda m: None, checkpoint_seconds=0)
    found = status.job_status(tmp_path)
    assert found.progress == ("coopt afpo 2x2 (2 runs x 9 generations or 125 episodes): "
                              "generations 0..2 stored, checkpoint at generation 3 "
                              "(124 episodes spent, 2 of 2 runs going on)")


def test_the_writer_is_named_only_while_it_lives(tmp_path):
    sweep(tmp_path)
    with locking.hold_directory(tmp_path, "sweep"):
        assert status.job_status(tmp_path).writer.startswith(f"pid {os.getpid()} (sweep started ")
    assert status.job_status(tmp_path).writer is None
    dead = {"pid": 2 ** 22 + 12345, "host": os.uname().nodename, "job": "sweep", "started": "x"}
    (tmp_path / locking.HOLDER).write_text(json.dumps(dead))   # a killed run's record
    assert status.job_status(tmp_path).writer is None


def test_a_study_folder_lists_its_jobs_and_the_exit_status_says_if_all_are_complete(tmp_path):
    sweep(tmp_path / "landscape")
    with pytest.raises(KeyboardInterrupt):
        coopt(tmp_path / "coopt-afpo", StoppingToy(5))
    (tmp_path / "logs").mkdir()
    found = _cli("status", str(tmp_path))
    assert found.returncode == 0, found.stderr
    lines = found.stdout.splitlines()
    assert [line.split(":")[0] for line in lines] == [str(tmp_path / "coopt-afpo"),
                                                        str(tmp_path / "landscape")]
    assert ": incomplete, " in lines[0] and ": complete, " in lines[1]
    assert _cli("status", "--require-complete", str(tmp_path)).returncode == 1
    assert _cli("status", "--require-complete", str(tmp_path / "landscape")).returncode == 0


def test_bad_directories_are_one_line_errors(tmp_path):
    _one_line_error(_cli("status", str(tmp_path / "missing")), "missing", "no such directory")
    _one_line_error(_cli("status", str(tmp_path)), "no landscape or co-optimization directory")
    (tmp_path / "manifest.json").write_text("{not json")
    _one_line_error(_cli("status", str(tmp_path)), "manifest.json", "not the manifest")
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(RecordFileError, match="neither a landscape"):
        status.job_status(tmp_path)
