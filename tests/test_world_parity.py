"""Parity with EvoGym 2.0.0 itself on its 19 fixed-world tasks: open-loop episodes of 3x3 bodies,
each robot at its task's start cell on the task's world (voxtaichi.worlds), positions after env
steps 1, 10, 50 and 100 against EvoGym's (tests/data/evogym_tasks_openloop.npz, recorded here
with EvoGym built by the reference's build_evogym.sh: per task 6 random viable 3x3 bodies and
random actions in [0.6, 1.6] held for 5 env steps, `gymnasium.make(task, body=body)`, positions
from `object_pos_at_time(get_time(), "robot")`; tests/data/README.md says how)."""

import numpy as np
import pytest

from conftest import DATA, open_loop_against_evogym
from voxtaichi.tasks.walker import Walker
from voxtaichi.worlds import fixed_world_tasks, task_world

TOLERANCE = 1e-9   # Walker-v0's standard, at env step 100


@pytest.fixture(scope="module")
def recorded():
    d = np.load(DATA / "evogym_tasks_openloop.npz")
    by_task = {}
    for k in range(int(d["n"])):
        by_task.setdefault(str(d[f"w{k}_task"]), []).append(k)
    return d, by_task


def test_every_fixed_world_task_is_recorded(recorded):
    _, by_task = recorded
    assert set(by_task) == set(fixed_world_tasks()) and all(len(k) == 6 for k in by_task.values())


@pytest.mark.parametrize("task", sorted(fixed_world_tasks()))
def test_positions_follow_evogym_on_the_tasks_world(recorded, task):
    d, by_task = recorded
    terrain, start = task_world(task)
    ks = by_task[task]
    pairs = open_loop_against_evogym(d, "w", ks, task=Walker(terrain=terrain, start_cell=start))
    for k, (got, ref) in zip(ks, pairs):
        assert list(d[f"w{k}_steps"]) == [0, 1, 10, 50, 100] and int(d[f"w{k}_done_at"]) == -1
        assert np.array_equal(got[0], ref[0]), "the start, to the bit"
        assert np.abs(got - ref).max() <= TOLERANCE, (k, np.abs(got - ref).max())
