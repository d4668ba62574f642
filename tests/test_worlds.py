"""voxtaichi.worlds: EvoGym's world files read by our own reader, and the 19 fixed-world tasks'
worlds and start cells shipped as data (benchmarks/derive_worlds.py)."""

import json

import numpy as np
import pytest

from conftest import DATA
from voxtaichi.terrain import FLAT, Terrain
from voxtaichi.worlds import WorldFileError, fixed_world_tasks, read_evogym_world, task_world

WORLDS = DATA / "evogym_worlds"
# EvoGym 2.0.0's tasks whose world is fixed voxels and the robot alone (the project's issue 33)
NINETEEN = {"Walker-v0", "BidirectionalWalker-v0", "UpStepper-v0", "DownStepper-v0",
            "ObstacleTraverser-v0", "ObstacleTraverser-v1", "Hurdler-v0", "GapJumper-v0",
            "PlatformJumper-v0", "Climber-v0", "Climber-v2", "Jumper-v0", "Flipper-v0",
            "Balancer-v0", "Balancer-v1", "AreaMaximizer-v0", "AreaMinimizer-v0",
            "WingspanMazimizer-v0", "HeightMaximizer-v0"}


def _same_arrays(a: Terrain, b: Terrain, dtype=np.float64) -> bool:
    x, y = a.arrays(dtype), b.arrays(dtype)
    return all(np.array_equal(getattr(x, f), getattr(y, f))
               for f in ("corners", "surface", "columns", "bounds", "cells"))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_walkers_world_file_is_the_flat_ground_bit_for_bit(dtype):
    width, height, objects = read_evogym_world(WORLDS / "Walker-v0.json")
    assert (width, height, list(objects)) == (100, 1, ["ground"])
    assert _same_arrays(Terrain(tuple(objects.values())), FLAT, dtype)
    shipped, start = task_world("Walker-v0")
    assert _same_arrays(shipped, FLAT, dtype) and start == (1, 1)


@pytest.mark.parametrize("task", ["UpStepper-v0", "GapJumper-v0"])
def test_the_shipped_worlds_are_evogyms_files(task):
    _, _, objects = read_evogym_world(WORLDS / f"{task}.json")
    shipped, _ = task_world(task)
    assert shipped.objects == tuple(objects.values())


def test_objects_keep_evogyms_bounding_box_and_orientation():
    raw = json.loads((WORLDS / "GapJumper-v0.json").read_text())
    width, _, objects = read_evogym_world(raw)
    for name, obj in objects.items():
        xs = [i % width for i in raw["objects"][name]["indices"]]
        ys = [i // width for i in raw["objects"][name]["indices"]]
        assert (obj.col, obj.row) == (min(xs), min(ys))          # EvoGym places by the box
        assert len(obj.cells) == max(ys) - min(ys) + 1 and len(obj.cells[0]) == max(xs) - min(xs) + 1
        assert sum(map(sum, obj.cells)) == len(xs)
    # UpStepper's steps rise to the right: the top of the ground, column by column
    up, _ = task_world("UpStepper-v0")
    cells = up.arrays().cells
    tops = [cells[cells[:, 0] == x, 1].max() for x in np.unique(cells[:, 0])]
    assert tops[0] == 0 and tops[-1] == max(tops) > 3 and np.all(np.diff(tops) >= 0)
    down, start = task_world("DownStepper-v0")
    cells = down.arrays().cells
    tops = [cells[cells[:, 0] == x, 1].max() for x in np.unique(cells[:, 0])]
    assert tops[0] == max(tops) and np.all(np.diff(tops) <= 0) and start[1] > tops[0]


def test_the_nineteen_tasks_and_their_start_cells():
    assert set(fixed_world_tasks()) == NINETEEN and len(fixed_world_tasks()) == 19
    starts = {}
    for task in fixed_world_tasks():
        terrain, start = task_world(task)
        occupied = {tuple(c) for c in terrain.arrays().cells.tolist()}
        assert start not in occupied, task                        # the robot starts in the open
        starts[task] = start
    assert starts["Walker-v0"] == starts["UpStepper-v0"] == (1, 1)
    assert starts["Jumper-v0"] == (32, 1) and starts["DownStepper-v0"] == (1, 11)
    assert starts["AreaMaximizer-v0"] == starts["HeightMaximizer-v0"] == (7, 1)


def test_worlds_that_are_not_fixed_voxels_are_refused_in_one_line():
    with pytest.raises(WorldFileError, match=r"object 'package' has soft voxels"):
        read_evogym_world(WORLDS / "Carrier-v0.json")
    loose = {"grid_width": 3, "grid_height": 1, "objects": {"ground": {
        "indices": [0, 1], "types": [5, 5], "neighbors": {"0": [], "1": []}}}}
    with pytest.raises(WorldFileError, match=r"\(0, 0\) and \(1, 0\) touch but are not connected"):
        read_evogym_world(loose)
    with pytest.raises(WorldFileError, match="not an EvoGym world file"):
        read_evogym_world({"objects": {}})
    outside = {"grid_width": 2, "grid_height": 1, "objects": {"g": {
        "indices": [5], "types": [5], "neighbors": {"5": []}}}}
    with pytest.raises(WorldFileError, match="outside the 2 x 1 grid"):
        read_evogym_world(outside)
    with pytest.raises(ValueError, match="unknown fixed-world task 'Carrier-v0'; choose one of Walker-v0"):
        task_world("Carrier-v0")


def test_a_body_that_would_start_inside_the_terrain_is_refused():
    import voxtaichi
    from voxtaichi.gym import WalkerEnv
    from voxtaichi.morphology import InvalidBodyError
    from voxtaichi.tasks.walker import Walker
    from voxtaichi.terrain import FixedObject

    walker = np.array([[3, 3, 3], [3, 0, 3], [3, 0, 3]])
    walled = Walker(terrain=FLAT.plus(FixedObject.box(3, 1, 1, 2)))     # a post at x = 3
    with pytest.raises(InvalidBodyError, match=r"body 0 overlaps the task's terrain at its start: "
                                               r"world cell \(3, 2\)"):
        voxtaichi.rollout_open_loop(walker[None], np.ones((1, 1, 9)), task=walled)
    with pytest.raises(InvalidBodyError, match="overlaps the task's terrain"):
        WalkerEnv(walker, task=walled)
    hollow = np.array([[3, 3, 3], [3, 0, 3], [3, 0, 0]])              # the post fits its gap
    clear = Walker(terrain=FLAT.plus(FixedObject.box(3, 1, 1, 1)))
    assert voxtaichi.rollout_open_loop(hollow[None], np.ones((1, 1, 9)), task=clear)["env_steps"][0] == 5
    for task in fixed_world_tasks():                         # every EvoGym task's start is clear
        terrain, start = task_world(task)
        occupied = terrain.occupancy
        assert not occupied[start[0]:start[0] + 5, start[1]:start[1] + 5].any(), task
