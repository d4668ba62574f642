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

from conftest import SCENE_STEPS as CHECKED_STEPS, replay_in_env

DATA = Path(__file__).parent / "data"
WORLDS = DATA / "evogym_worlds"
# the robot's start cell in each task (EvoGym's add_from_array in the task's constructor)
START = {"Pusher-v0": (1, 1), "Pusher-v1": (13, 1), "Carrier-v0": (1, 1), "Carrier-v1": (1, 4),
         "Thrower-v0": (1, 1), "BeamToppler-v0": (1, 1), "BeamSlider-v0": (1, 1),
         "Lifter-v0": (2, 3), "Catcher-v0": (22, 1)}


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
            n = compile_grid(body.grid, (body.col, body.row)).n_points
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
    import dataclasses

    from voxtaichi.scene import compile_for_task
    from voxtaichi.tasks.suite import get_task

    sunk = dataclasses.replace(get_task("Carrier-v0"),
                               passive=(PassiveBody("package", np.full((2, 3), 2), 3, 0),))
    with pytest.raises(SceneError, match=r"'package' overlaps the terrain at world cell \(3, 0\)"):
        compile_for_task(np.full((1, 3, 3), 3), sunk)
    rigid_on_fixed = {"grid_width": 3, "grid_height": 1, "objects": {"deck": {
        "indices": [0, 1], "types": [5, 1], "neighbors": {"0": [1], "1": [0]}}}}
    with pytest.raises(WorldFileError, match="a rigid voxel touches a fixed one"):
        read_evogym_scene(rigid_on_fixed)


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


SCENE_TASKS = ("Carrier-v0", "Carrier-v1", "Pusher-v0", "Pusher-v1", "Thrower-v0", "BeamToppler-v0",
               "BeamSlider-v0", "Lifter-v0")


def test_package_tasks_observe_and_reward_as_evogym(episodes):
    """The registered tasks with passive bodies, through their Gymnasium env: each env step's
    reward within 1e-9 of EvoGym's up to step 100, observations within 1e-8 (velocities
    amplify round-off), EvoGym's observation width."""
    from voxtaichi.tasks.suite import get_task, task_names

    assert set(SCENE_TASKS) <= set(task_names())
    checked = set()
    for task, g, *_ in episodes:
        if task not in SCENE_TASKS:
            continue
        assert len(g["rewards"]) == 100
        worst_reward, observed, ends = replay_in_env(g["body"], get_task(task), g)
        assert observed.shape[1:] == g["obs"][0].shape
        assert ends == []                          # EvoGym's episodes ran the 100 steps
        assert worst_reward < 1e-9, (task, worst_reward)
        assert np.abs(observed - g["obs"]).max() < 1e-8, task
        checked.add(task)
    assert checked == set(SCENE_TASKS)


def test_a_scene_task_runs_everywhere_by_name():
    """rollout_open_loop and evaluate_mlp on a task with a package: the package is simulated
    with each robot (its points follow the robot's), the fitness is the task's."""
    import voxtaichi
    from voxtaichi.mlp import mlp_dims

    bodies = np.array([[[3, 3, 3], [3, 0, 3], [3, 0, 3]], [[4, 4, 4], [1, 1, 1], [3, 0, 3]]])
    actions = np.random.default_rng(0).uniform(0.6, 1.6, (2, 20, 9))
    out = voxtaichi.rollout_open_loop(bodies, actions, task="Carrier-v0", max_env_steps=100)
    assert out["positions"].shape[2] == 28 and np.isfinite(out["positions"][:, :, :28]).all()
    np.testing.assert_allclose(out["fitness"], np.nansum(out["rewards"], axis=1) - 0.05 * 20)
    weights = np.random.default_rng(1).normal(0, 0.3, (2, mlp_dims((3, 3), task="Carrier-v0").n_params))
    mlp = voxtaichi.evaluate_mlp(bodies, weights, task="Carrier-v0", max_env_steps=50)
    assert mlp_dims((3, 3), task="Carrier-v0").obs_dim == 6 + 32 and np.isfinite(mlp["fitness"]).all()
    with pytest.raises(SceneError, match="body 0: passive body 'package' overlaps the robot"):
        voxtaichi.rollout_open_loop(np.full((1, 7, 7), 3), np.ones((1, 1, 49)), task="Carrier-v0")


def test_scene_fitness_gradients_match_finite_differences():
    """The differentiable episode of Carrier-v0 (the package starts on the robot, so its pair
    with the robot is in contact from the first steps): d fitness / d actions, through the
    package's sensors and reward, against central differences."""
    import torch

    from evo.trainers.gradient import open_loop_policy
    from voxtaichi import autograd
    from voxtaichi.physics.cache import thread_cache
    from voxtaichi.scene import compile_for_task
    from voxtaichi.tasks.suite import get_task

    task = get_task("Carrier-v0")
    sim = thread_cache().diff_simulator(
        compile_for_task(np.array([[[1, 3, 4], [2, 4, 1], [3, 0, 3]]]), task), 5)
    theta0 = np.random.default_rng(3).uniform(-0.5, 0.5, (1, 4, sim.n_actions))

    def fitness(theta, grad=False):
        theta = torch.tensor(theta, requires_grad=grad)
        value = autograd.episode(sim, open_loop_policy(theta), 4, task=task)["fitness"].sum()
        if grad:
            value.backward()
            return float(value), theta.grad.numpy()
        return float(value)

    _, grad = fitness(theta0, grad=True)
    direction = np.random.default_rng(4).normal(size=theta0.shape)
    eps = 1e-7
    fd = (fitness(theta0 + eps * direction) - fitness(theta0 - eps * direction)) / (2 * eps)
    np.testing.assert_allclose(np.sum(grad * direction), fd, rtol=1e-4, atol=1e-9)


def test_shipped_scene_worlds_are_evogyms_world_files():
    """voxtaichi/data/scene_worlds.json (derived from EvoGym's source) against the world files
    copied into tests/data: the same terrain and the same passive bodies, in EvoGym's order."""
    from voxtaichi.worlds import scene_task_world, scene_world_tasks

    checked = 0
    for task in scene_world_tasks():
        path = WORLDS / f"{task}.json"
        if not path.exists():
            continue
        terrain, start, passive = scene_task_world(task)
        expected_terrain, expected_passive = world(task)
        assert terrain == expected_terrain and start == START[task], task
        assert passive == tuple(scene_order(expected_passive)), task
        checked += 1
    assert checked == 8


def test_catcher_observes_and_rewards_as_evogym_and_draws_its_world_from_the_seed(episodes):
    """Catcher-v0 moves its package and pegs by an offset drawn each episode: with EvoGym's
    recorded offsets, each env step's reward is within 1e-9 of EvoGym's and the observations
    within 1e-8; by name, the episode's seed draws the offset (the same seed, the same world)."""
    import dataclasses

    from voxtaichi.scene import compile_for_task
    from voxtaichi.tasks.suite import get_task

    task = get_task("Catcher-v0")
    checked = 0
    for name, g, *_ in episodes:
        if name != "Catcher-v0":
            continue
        dx, dy = (int(v) for v in g["offsets"])
        placed = dataclasses.replace(task, passive=tuple(b.moved(dx, dy) for b in task.passive),
                                     offsets=None)
        worst, observed, _ends = replay_in_env(g["body"], placed, g)
        assert worst < 1e-9 and np.abs(observed - g["obs"]).max() < 1e-8
        checked += 1
    assert checked == 3
    (x_lo, x_hi), (y_lo, y_hi) = task.offsets
    places = {seed: [(b.col, b.row) for b in task.passive_for(seed)] for seed in range(40)}
    assert places[3] == [(b.col, b.row) for b in task.passive_for(3)]
    shifts = {(p[0][0] - task.passive[0].col, p[0][1] - task.passive[0].row) for p in places.values()}
    assert len(shifts) > 10 and all(x_lo <= x <= x_hi and y_lo <= y <= y_hi for x, y in shifts)
    batch = compile_for_task(np.full((2, 3, 3), 3), task, seeds=[3, 4])
    package = slice(batch.robot_points[0], batch.robot_points[0] + 6)
    assert not np.array_equal(batch.positions[0, package], batch.positions[1, package])
