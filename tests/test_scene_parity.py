"""Scenes with passive bodies against EvoGym 2.0.0's own episodes (tests/data/evogym_worlds/README.md):
the robot and every box, package and beam of nine of its tasks, open loop, to env step 100."""

from pathlib import Path

import numpy as np
import pytest

from voxtaichi.bodies import compile_bodies, compile_grid
from voxtaichi.morphology import InvalidBodyError
from voxtaichi.physics.simulator import Simulator
from voxtaichi.scene import PassiveBody, SceneError, compile_scene, scene_order
from voxtaichi.terrain import FixedObject, Terrain
from voxtaichi.worlds import WorldFileError, read_evogym_scene

DATA = Path(__file__).parent / "data"
WORLDS = DATA / "evogym_worlds"
# the robot's start cell in each task (EvoGym's add_from_array in the task's constructor)
START = {"Pusher-v0": (1, 1), "Pusher-v1": (13, 1), "Carrier-v0": (1, 1), "Carrier-v1": (1, 4),
         "Thrower-v0": (1, 1), "BeamToppler-v0": (1, 1), "BeamSlider-v0": (1, 1),
         "Lifter-v0": (2, 3), "Catcher-v0": (22, 1)}
CHECKED_STEPS = (1, 10, 50, 100)            # the fixture's positions after these env steps


def _only(path, kind):
    _, _, fixed, passive = read_evogym_scene(path)
    return next(iter((passive if kind == "passive" else fixed).values()))


def world(task: str, offsets=None) -> tuple[Terrain, list[PassiveBody]]:
    """A task's terrain and passive bodies; Catcher-v0's package and pegs at the episode's
    offsets (EvoGym draws them at random)."""
    if task == "Catcher-v0":
        ox, oy = offsets
        _, _, fixed, _ = read_evogym_scene(WORLDS / "Walker-v0.json")
        package, peg = _only(WORLDS / "package.json", "passive"), _only(WORLDS / "peg.json", "fixed")
        pegs = (FixedObject(17 + ox, 39 + oy, peg.cells), FixedObject(19 + ox, 25 + oy, peg.cells))
        return (Terrain((*fixed.values(), *pegs)),
                [PassiveBody("package", package.cells, 21 + ox, 41 + oy)])
    _, _, fixed, passive = read_evogym_scene(WORLDS / f"{task}.json")
    return Terrain(tuple(fixed.values())), list(passive.values())


@pytest.fixture(scope="module")
def episodes():
    d = np.load(DATA / "evogym_scenes_openloop.npz")
    out = []
    for k in range(int(d["n"])):
        g = {key[len(f"s{k}_"):]: d[key] for key in d.files if key.startswith(f"s{k}_")}
        task = str(g["task"])
        terrain, passive = world(task, g.get("offsets"))
        scene = compile_scene(g["body"], passive, start=START[task])
        out.append((task, g, terrain, passive, scene))
    return out


def test_every_object_follows_evogym_to_1e_9_at_env_step_100(episodes):
    scenes = compile_bodies([e[4] for e in episodes])
    sim = Simulator(1, scenes.max_points, scenes.max_springs, scenes.max_voxels,
                    max_steps_per_call=100, max_actions=int(scenes.n_actuators.max()))
    worst, moved = {}, {}
    for task, g, terrain, passive, scene in episodes:
        sim.set_terrain(terrain)
        sim.load(compile_bodies([scene]))
        actions = np.zeros((1, 20, sim.n_actions))
        actions[0, :, :g["actions"].shape[1]] = g["actions"]
        sim.set_actions(actions)
        history = sim.step(100, 5)
        ranges, at = {"robot": (0, scene.n_robot_points)}, scene.n_robot_points
        for body in scene_order(passive):
            n = compile_grid(body.cells, (body.col, body.row)).n_points
            ranges[body.name], at = (at, at + n), at + n
        for i, t in enumerate(CHECKED_STEPS):
            for name, (a, b) in ranges.items():
                error = np.abs(history[0, t - 1, a:b].T - g[f"pos_{name}"][i + 1]).max()
                worst[task] = max(worst.get(task, 0.0), error)
        for name, (a, b) in list(ranges.items())[1:]:
            shift = np.abs(g[f"pos_{name}"][-1] - g[f"pos_{name}"][0]).max()
            moved[task] = max(moved.get(task, 0.0), shift)
    assert len(worst) == 9 and max(worst.values()) < 1e-9, worst
    # the passive bodies really move: carried, thrown, lifted or falling onto the robot
    assert sum(shift > 0.01 for shift in moved.values()) >= 4, moved


def test_contacts_between_two_objects_count_once_and_within_one_twice():
    """A soft package dropped onto the robot: it lands on the robot (its pair with the robot
    counts once), and the robot-only scene keeps its own trajectory until the package arrives."""
    robot = np.array([[1, 1, 1], [1, 1, 1], [3, 3, 3]])
    package = PassiveBody("package", np.full((2, 3), 2), 1, 5)
    scene = compile_scene(robot, [package], start=(1, 1))
    alone = compile_bodies([robot], start=(1, 1)).compiled[0]
    assert scene.n_robot_points == alone.n_points and scene.n_points == alone.n_points + 12
    assert (scene.objects[:alone.n_voxels] == 0).all() and (scene.objects[alone.n_voxels:] == 1).all()
    assert (scene.spring_actuators[alone.n_springs:] == -1).all()
    batch = compile_bodies([scene, alone])
    sim = Simulator.for_bodies(batch, max_steps_per_call=50)
    sim.set_actions(np.full((2, 10, sim.n_actions), 1.0))
    history = sim.step(50, 5)
    robot_pts = slice(0, alone.n_points)
    assert np.array_equal(history[0, 0, robot_pts], history[1, 0, robot_pts])   # not yet touched
    assert not np.allclose(history[0, -1, robot_pts], history[1, -1, robot_pts])  # it landed
    package_y = history[0, :, alone.n_points:scene.n_points, 1]
    assert package_y[-1].min() < package_y[0].min() - 0.05        # it fell onto the robot


def test_bad_scenes_get_one_line():
    with pytest.raises(SceneError, match="overlaps the robot at world cell"):
        compile_scene(np.full((3, 3), 3), [PassiveBody("box", np.ones((1, 1)), 2, 2)], start=(1, 1))
    with pytest.raises(SceneError, match="materials \\[3\\] are not passive"):
        PassiveBody("motor", np.full((1, 2), 3), 0, 0)
    with pytest.raises(InvalidBodyError):
        compile_scene(np.zeros((3, 3)), [], start=(1, 1))
    soft_terrain = {"grid_width": 3, "grid_height": 1, "objects": {"deck": {
        "indices": [0, 1], "types": [5, 2], "neighbors": {"0": [1], "1": [0]}}}}
    with pytest.raises(WorldFileError, match="mixes fixed and movable voxels"):
        read_evogym_scene(soft_terrain)


def test_the_differentiable_driver_runs_scenes_as_the_forward_driver():
    """A soft package on a robot, 20 control steps of random actions: the differentiable driver's
    trajectory is the forward driver's, bit for bit, robot and package."""
    from voxtaichi.physics.cache import thread_cache

    robot = np.array([[1, 3, 4], [2, 4, 1], [3, 0, 3]])
    scene = compile_scene(robot, [PassiveBody("package", np.full((2, 3), 2), 1, 5)], start=(1, 1))
    sim = thread_cache().diff_simulator(compile_bodies([scene]), 5)
    rng = np.random.default_rng(0)
    fast = diff = start = sim.initial_state()
    live = np.ones(1, bool)
    for _ in range(20):
        action = rng.uniform(0.6, 1.6, (1, sim.n_actions))
        a, b = sim.forward_fast(*fast, action, live), sim.forward(*diff, action, live)
        np.testing.assert_array_equal(a[0], b[0])
        fast, diff = (a[0][:, -1], a[1], a[2]), (b[0][:, -1], b[1], b[2])
    package = slice(scene.n_robot_points, scene.n_points)
    assert np.abs(fast[0][0, package] - start[0][0, package]).max() > 0.05   # it was moved
