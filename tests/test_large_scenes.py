"""Large scenes against EvoGym 2.0.0's own episodes (tests/data/evogym_worlds/README.md):
BridgeWalker-v0, CaveCrawler-v0 and Climber-v1 (one object mixing fixed and soft voxels) and
Traverser-v0 (27 loose rigid blocks, a scene of 324 points) with 3x3 and 5x5 robots, and the
eight tasks with boxes, packages and beams with 5x5 robots; open loop, to env step 100."""

from pathlib import Path

import numpy as np
import pytest

from voxtaichi.physics.simulator import Simulator
from voxtaichi.scene import PassiveBody, SceneError, compile_for_task, scene_order, spans
from voxtaichi.tasks.suite import get_task

from conftest import SCENE_STEPS as CHECKED_STEPS, replay_in_env

DATA = Path(__file__).parent / "data"
SOFT_TASKS = ("BridgeWalker-v0", "CaveCrawler-v0", "Climber-v1")
# BridgeWalker-v0's long deck span (cells 30-45, which the robot never reaches) sags onto the
# bridge's own ground at env step 26, its centre on the joint of two ground voxels. From there on
# EvoGym's own runs differ with round-off alone (tests/data/evogym_bridge_spread.npz: the bridge
# built at other x offsets), so the span is held to one of those runs instead of the episode's.
BRIDGE_CONTACT_STEP = 26
LONG_SPAN_X = (3.0, 4.6)


@pytest.fixture(scope="module")
def episodes():
    d = np.load(DATA / "evogym_large_scenes_openloop.npz")
    return [{key[len(f"s{k}_"):]: d[key] for key in d.files if key.startswith(f"s{k}_")}
            for k in range(int(d["n"]))]


def _evogym_index(ours: np.ndarray, theirs: np.ndarray) -> np.ndarray:
    """For each of our points [n, 2], EvoGym's point [2, m] at the same starting place (EvoGym's
    object holds its fixed points too; ours only the movable voxels' points)."""
    distance = np.abs(ours[:, None, :] - theirs.T[None, :, :]).max(axis=2)
    index = distance.argmin(axis=1)
    assert (distance[np.arange(len(ours)), index] < 1e-12).all()
    assert len(set(index.tolist())) == len(index)            # one EvoGym point each
    return index


def _histories(episodes) -> list:
    """Each episode's positions [100, P, 2], simulated task by task (one batch each)."""
    out = [None] * len(episodes)
    for name in dict.fromkeys(str(g["task"]) for g in episodes):
        task = get_task(name)
        ks = [k for k, g in enumerate(episodes) if str(g["task"]) == name]
        batch = compile_for_task([episodes[k]["body"] for k in ks], task)
        sim = Simulator.for_bodies(batch, max_steps_per_call=100, terrain=task.terrain)
        actions = np.zeros((len(ks), 20, sim.n_actions))
        for row, k in enumerate(ks):
            actions[row, :, :episodes[k]["actions"].shape[1]] = episodes[k]["actions"]
        sim.set_actions(actions)
        history = sim.step(100, 5)
        for row, k in enumerate(ks):
            out[k] = (batch.compiled[row], history[row])
    return out


def _long_span(positions: np.ndarray) -> np.ndarray:
    """Mask of the bridge points [n, 2] on BridgeWalker-v0's long span, pillars included."""
    return (positions[:, 0] > LONG_SPAN_X[0] - 1e-9) & (positions[:, 0] < LONG_SPAN_X[1] + 1e-9)


def _nearest_evogym_run(ours: np.ndarray, theirs: np.ndarray, step: int) -> float:
    """Difference of our points [n, 2] from the closest of EvoGym's bridge-alone runs at `step`
    (`theirs`: the points' indices in EvoGym's bridge object, the same in every run)."""
    d = np.load(DATA / "evogym_bridge_spread.npz")
    runs = d["positions"][:, list(d["steps"]).index(step)][:, :, theirs]
    return min(np.abs(ours - run.T).max() for run in runs)


def episode_errors(g: dict, scene, history: np.ndarray) -> tuple[float, dict]:
    """Worst difference of every object from EvoGym's episode `g` at the checked env steps (up
    to its end), and how far each passive body moved. BridgeWalker-v0's long span is compared,
    from its contact with the ground on, with the nearest of EvoGym's own bridge-alone runs."""
    task = get_task(str(g["task"]))
    start = {name: g[f"pos_{name}"][0] for name in g["names"]}
    rows = {"robot": (np.arange(scene.n_robot_points), slice(None))}
    for name, span in spans(task.passive).items():
        ours = scene.n_robot_points + span.offset + np.arange(span.count)
        rows[name] = (ours, _evogym_index(scene.positions[ours], start[name]))
    last = int(g["done_at"]) if g["done_at"] > 0 else 100
    worst = 0.0
    for i, t in enumerate(CHECKED_STEPS):
        if t > last:
            break
        for name, (ours, theirs) in rows.items():
            error = np.abs(history[t - 1, ours].T - g[f"pos_{name}"][i + 1][:, theirs])
            if task.name == "BridgeWalker-v0" and name != "robot" and t >= BRIDGE_CONTACT_STEP:
                span = _long_span(scene.positions[ours])
                worst = max(worst, _nearest_evogym_run(history[t - 1, ours[span]], theirs[span], t))
                error = error[:, ~span]
            worst = max(worst, float(error.max()))
    moved = {name: float(np.abs(history[last - 1, ours] - scene.positions[ours]).max())
             for name, (ours, _) in list(rows.items())[1:]}
    return worst, moved


def test_every_object_follows_evogym_to_1e_9_at_env_step_100(episodes):
    worst, moved = {}, {}
    for g, (scene, history) in zip(episodes, _histories(episodes)):
        name = str(g["task"])
        error, shifts = episode_errors(g, scene, history)
        worst[name] = max(worst.get(name, 0.0), error)
        moved[name] = max([moved.get(name, 0.0), *shifts.values()])
    assert set(SOFT_TASKS) | {"Traverser-v0"} <= set(worst) and len(worst) == 12
    assert max(worst.values()) < 1e-9, worst
    # soft terrain gives way: the bridge, the cave's soft voxels and the pipe's walls move
    assert all(moved[name] > 1e-3 for name in SOFT_TASKS), moved


def test_large_scene_tasks_observe_and_reward_as_evogym(episodes):
    """Each env step's reward within 1e-9 of EvoGym's up to step 100 (or the episode's end),
    observations within 1e-8 at the recorded steps, EvoGym's observation width; CaveCrawler's
    floor and ceiling read its soft voxels where they are, Traverser's floor its blocks."""
    checked = set()
    for g in episodes:
        name = str(g["task"])
        worst_reward, observed, ends = replay_in_env(g["body"], get_task(name), g)
        assert observed.shape[1:] == g["obs"][0].shape
        assert ends == ([int(g["done_at"])] if g["done_at"] > 0 else []), name
        assert worst_reward < 1e-9, (name, worst_reward)
        assert np.abs(observed - g["obs"][:len(observed)]).max() < 1e-8, name
        checked.add(name)
    assert checked >= set(SOFT_TASKS) | {"Traverser-v0"}


def test_fixed_points_never_move_and_anchor_the_soft_voxels():
    """A soft deck held by fixed posts at both ends, a robot walking on it: the deck's points on
    the posts stay exactly where they were, the rest sag under the robot."""
    import dataclasses

    from voxtaichi.scene import soft_terrain

    deck = PassiveBody("deck", ((5, 2, 2, 2, 2, 2, 2, 5), (5, 0, 0, 0, 0, 0, 0, 5)), 2, 1)
    task = dataclasses.replace(get_task("BridgeWalker-v0"), passive=(deck,), start_cell=(4, 3),
                               terrain=get_task("Walker-v0").terrain.plus(*soft_terrain([deck])))
    batch = compile_for_task([np.full((2, 2), 3)], task)
    scene = batch.compiled[0]
    fixed = scene.fixed_points
    assert len(fixed) == 4 and batch.anchor_base[0] == scene.n_robot_points
    sim = Simulator.for_bodies(batch, max_steps_per_call=50, terrain=task.terrain)
    sim.set_actions(np.tile([1.6, 0.6, 1.6, 0.6], (1, 10, 1)))
    history = sim.step(50, 5)
    assert np.array_equal(history[0, -1, fixed], scene.positions[fixed])
    deck_points = np.arange(scene.n_robot_points, scene.n_points)
    free = np.setdiff1d(deck_points, fixed)
    assert (history[0, -1, free, 1] < scene.positions[free, 1] - 1e-3).any()     # it sags


def test_bad_soft_terrain_gets_one_line():
    with pytest.raises(SceneError, match="a rigid voxel touches a fixed one"):
        PassiveBody("deck", ((5, 1),), 0, 0)
    peg = PassiveBody("peg", ((5, 5, 5),), 0, 3)          # all fixed: Catcher's pegs
    compiled, _ = peg.compiled()
    assert peg.held and not peg.anchored and len(compiled.fixed_points) == compiled.n_points == 8
    assert not compiled.voxel_rigid.any()                  # never clamped as rigid voxels are
    from voxtaichi.scene import soft_terrain
    with pytest.raises(SceneError, match="at most one passive body with fixed voxels"):
        soft_terrain([PassiveBody("a", ((5, 2),), 0, 0), PassiveBody("b", ((5, 2),), 4, 0)])


def test_the_soft_terrain_tasks_take_their_order_from_evogym():
    """The world's soft object is the scene's only passive body; its fixed voxels are terrain
    it owns, and the renderer draws its movable voxels with their materials."""
    for name in SOFT_TASKS:
        task = get_task(name)
        (body,) = scene_order(task.passive)
        owned = [o for o in task.terrain.objects if o.owner == 1]
        assert len(owned) == 1 and body.anchored
        assert sum(map(sum, owned[0].cells)) == int((body.grid == 5).sum())


def test_robots_of_different_tasks_share_one_batch_bit_for_bit():
    """A flat world, steps, a package and soft terrain in one batch (each robot on its task's
    world, `Simulator.set_terrain` of several and `load(..., worlds=)`): every robot follows
    its own task's single-task trajectory bit for bit."""
    from voxtaichi.bodies import compile_bodies

    names = ("Walker-v0", "UpStepper-v0", "Carrier-v0", "Climber-v1")
    body = np.array([[3, 4, 3], [1, 2, 1], [3, 0, 4]])
    rng = np.random.default_rng(5)
    actions = rng.uniform(0.6, 1.6, (len(names), 6, 7))
    alone = []
    for k, name in enumerate(names):
        task = get_task(name)
        batch = compile_for_task([body], task)
        sim = Simulator.for_bodies(batch, max_steps_per_call=30, terrain=task.terrain)
        sim.set_actions(actions[k:k + 1, :, :sim.n_actions])
        alone.append(sim.step(30, 5)[0, :, :batch.n_points[0]])
    scenes = [compile_for_task([body], get_task(name)).compiled[0] for name in names]
    mixed = compile_bodies(scenes)
    sim = Simulator.for_bodies(mixed, max_steps_per_call=30,
                               terrain=[get_task(name).terrain for name in names])
    sim.load(mixed, worlds=np.arange(len(names)))
    sim.set_actions(actions[:, :, :sim.n_actions])
    history = sim.step(30, 5)
    for k, name in enumerate(names):
        np.testing.assert_array_equal(history[k, :, :mixed.n_points[k]], alone[k], err_msg=name)
    assert not np.array_equal(alone[0][-1, :16], alone[1][-1, :16])    # the worlds differ
    with pytest.raises(ValueError, match="one of the 4 worlds loaded"):
        sim.load(mixed, worlds=[0, 1, 2, 4])


def test_the_differentiable_driver_runs_soft_terrain_and_several_worlds():
    """A Climber-v1 robot (soft walls: fixed points, a scene too large for local structs) and a
    Walker-v0 robot in one DiffSimulator, each on its own world: its trajectory is the forward
    driver's bit for bit, the fixed points never move, and its gradients match central
    differences over a control step with the walls in contact."""
    from voxtaichi.bodies import compile_bodies
    from voxtaichi.physics.diff import DiffSimulator

    names = ("Climber-v1", "Walker-v0")
    body = np.array([[3, 4, 3], [1, 2, 1], [3, 0, 4]])
    batch = compile_bodies([compile_for_task([body], get_task(name)).compiled[0] for name in names])
    sim = DiffSimulator(2, batch.max_points, batch.max_springs, batch.max_voxels, env_steps=5,
                        max_actions=int(batch.n_actuators.max()),
                        terrain=[get_task(name).terrain for name in names])
    sim.load(batch, worlds=[0, 1])
    assert sim.layout.global_state
    rng = np.random.default_rng(3)
    fast = diff = start = sim.initial_state()
    for _ in range(3):
        action = rng.uniform(0.6, 1.6, (2, sim.n_actions))
        a, b = sim.forward_fast(*fast, action), sim.forward(*diff, action)
        for got, want in zip(b, a):
            np.testing.assert_array_equal(got, want)
        fast, diff = (a[0][:, -1], a[1], a[2]), (b[0][:, -1], b[1], b[2])
    held = sim.held.to_numpy()[0, :batch.n_points[0]] > 0
    moved = np.abs(fast[0][0, :batch.n_points[0]] - start[0][0, :batch.n_points[0]]).max(axis=1)
    assert held.sum() == batch.n_fixed[0] and moved[held].max() == 0.0 and moved.max() > 1e-2
    walls = [k for k, (n, rec) in enumerate(zip(sim.n_rec.to_numpy()[:, 0], sim.rec.to_numpy()[:, 0]))
             if (rec[:n, 4] >= 0).any()]
    assert walls                                   # the last segment touched the terrain

    n_pts = sim.dims[0]
    w_x = rng.normal(size=(2, sim.env_steps, n_pts, 2))
    w_v, w_vt = rng.normal(size=(2, 2, n_pts, 2)) * 1e-3

    def loss(a):
        x_env, v_end, vt_end, _ = sim.forward(*fast, a)
        return np.sum(w_x * x_env) + np.sum(w_v * v_end) + np.sum(w_vt * vt_end)

    grad = sim.vjp(*fast, action, w_x, w_v, w_vt)[3]
    direction = rng.normal(size=action.shape)
    eps = 1e-6
    fd = (loss(action + eps * direction) - loss(action - eps * direction)) / (2 * eps)
    assert abs(np.sum(grad * direction) - fd) <= 1e-4 * abs(fd), (np.sum(grad * direction), fd)
