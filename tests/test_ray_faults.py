"""Ray through failures: a task whose worker dies is run again with the same result; on a real
multi-node cluster (benchmarks/ray_faults.py) a sweep and a co-optimization survive a killed
worker node and a killed driver with records identical to a local run."""

import os
from pathlib import Path

import pytest

from evo.executors import RayExecutor


def _dies_once(marker: str, value: int) -> int:
    """Kills its own worker process the first time it runs (as a lost node would), then answers."""
    path = Path(marker)
    if not path.exists():
        path.write_text("died once")
        os._exit(1)
    return value * value


def test_a_task_lost_with_its_worker_runs_again_and_says_so(tmp_path):
    lines = []
    with RayExecutor(num_cpus=1, log=lines.append) as runner:
        results = dict(runner.map_unordered(_dies_once, [(str(tmp_path / f"m{i}"), i) for i in range(3)]))
    assert results == {0: 0, 1: 1, 2: 4}
    assert runner.redone == 3 and len(lines) == 3
    assert all("was lost with its node or worker (WorkerCrashedError); running it again, attempt 2 of 3"
               in line for line in lines), lines


def _always_dies() -> None:
    os._exit(1)


def test_a_task_lost_every_time_fails_the_run_after_its_attempts():
    import ray.exceptions

    lines = []
    with RayExecutor(num_cpus=1, log=lines.append, max_attempts=2) as runner:
        with pytest.raises(ray.exceptions.WorkerCrashedError):
            list(runner.map_unordered(_always_dies, [()]))
    assert len(lines) == 1


def _fails() -> None:
    raise ValueError("the task's own error")


def test_an_error_of_the_task_itself_is_not_retried():
    lines = []
    with RayExecutor(num_cpus=1, log=lines.append) as runner:
        with pytest.raises(ValueError, match="the task's own error"):
            list(runner.map_unordered(_fails, [()]))
    assert lines == [] and runner.redone == 0


@pytest.mark.slow
def test_multi_node_cluster_through_a_killed_node_and_a_killed_driver(tmp_path):
    from benchmarks.ray_faults import run

    outcomes = []
    assert run(tmp_path, outcomes) == 0
    assert len(outcomes) == 6 and all(same for _, _, same, _ in outcomes), outcomes
    for job in ("sweep", "coopt"):
        (note,) = [n for j, how, _, n in outcomes if j == job and "node SIGKILLed" in how]
        assert "0 task(s) redone" not in note, note    # a task was in flight on the killed node
