"""The world and the task as data: terrains other than Walker-v0's ground and a second task,
both added without touching voxtaichi/physics/ (voxtaichi.terrain, voxtaichi.tasks)."""

import dataclasses

import numpy as np
import pytest

import voxtaichi
from voxtaichi.gaits import travelling_wave
from voxtaichi.gym import WalkerEnv
from voxtaichi.physics.constants import GROUND_CELLS, VOXEL_SIZE
from voxtaichi.tasks import StepOutcome
from voxtaichi.tasks import walker
from voxtaichi.tasks.arrays import namespace
from voxtaichi.tasks.walker import WALKER, Walker
from voxtaichi.terrain import FLAT, FixedObject, Terrain

BODY = [[3, 3, 3], [3, 0, 3], [3, 0, 3]]          # starts at cells (1..3, 1..3): x in [0.1, 0.4]
GAIT = travelling_wave((3, 3), 40, period=4)      # walks right: past x = 0.9 in 200 env steps
WALL_X = 5 * VOXEL_SIZE                            # a wall's left face, 0.1 right of the robot
WALL = FLAT.plus(FixedObject.box(5, 1, 1, 6))      # one voxel wide, six tall, on the ground
STEP = Terrain.from_heights([1] * 6 + [2] * (GROUND_CELLS - 6))   # one voxel up at x = 0.6


@dataclasses.dataclass(frozen=True)
class Jumper:
    """A second task: jump high. The reward is the rise of the best centre-of-mass height so
    far, so the fitness (before control penalties) is the highest COM y reached minus the
    starting one; an unstable step ends the episode without penalty. Walker's observation."""

    name: str = "best-height"
    version: int = 1
    terrain: Terrain = FLAT
    start_cell: tuple = (1, 1)
    horizon: int = 500

    def observation_dim(self, n_points):
        return walker.observation_dim(n_points)

    def observation(self, frame, velocities, carry, obs_dim=None):
        return walker.observation(frame.positions, velocities, frame.n_points, obs_dim)

    def start(self, frame, seeds):
        return {"best": frame.com[:, 1]}

    def step(self, before, after, unstable, carry):
        y, best = after.com[:, 1], carry["best"]
        higher = namespace(y).where(y > best, y, best)
        return StepOutcome(higher - best, np.asarray(unstable), {"best": higher}, {})


def _episode(task, bodies=(BODY,), n_control=40):
    return voxtaichi.rollout_open_loop(np.array(bodies), np.broadcast_to(
        GAIT[:n_control], (len(bodies), n_control, 9)), task=task)


def _bits(a):
    a = np.ascontiguousarray(a)
    return a.view(np.uint64 if a.itemsize == 8 else np.uint32)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_flat_terrain_is_walker_ground_as_the_kernel_computed_it(dtype):
    """Terrain.flat() holds the very numbers the compiled-in ground used: corners
    0.0 + g * 0.1 and 0.1 - r * 0.1 in the simulator's precision, top and bottom sides on the
    surface, left only at x = 0, right only at x = 10; one voxel per column."""
    arrays = Terrain.flat().arrays(dtype)
    g = np.arange(GROUND_CELLS)
    real = np.dtype(dtype).type
    x0 = real(0.0) + g.astype(dtype) * real(VOXEL_SIZE)
    x1 = real(0.0) + (g + 1).astype(dtype) * real(VOXEL_SIZE)
    top, bottom = real(0.1 - 0.0 * VOXEL_SIZE), real(0.1 - 1.0 * VOXEL_SIZE)
    expected = np.stack([np.stack([x0, np.full_like(x0, top)], 1),
                         np.stack([x1, np.full_like(x0, top)], 1),
                         np.stack([x1, np.full_like(x0, bottom)], 1),
                         np.stack([x0, np.full_like(x0, bottom)], 1)], axis=1)
    assert arrays.corners.dtype == dtype
    np.testing.assert_array_equal(_bits(arrays.corners), _bits(expected))
    surface = np.ones((GROUND_CELLS, 4), np.int32)
    surface[:-1, 1] = 0
    surface[1:, 3] = 0
    np.testing.assert_array_equal(arrays.surface, surface)
    np.testing.assert_array_equal(arrays.columns, np.arange(GROUND_CELLS + 1))
    np.testing.assert_array_equal(arrays.bounds, np.array([0.0, 0.0, x1[-1], top], dtype))
    assert Terrain.flat() == FLAT == WALKER.terrain


def test_terrain_arrays_follow_evogym_objects():
    """Surface sides are those without a connected voxel across them (voxels of different
    objects are not connected); voxels are listed by column; bad objects are refused."""
    arrays = STEP.arrays()
    assert arrays.corners.shape == (GROUND_CELLS * 2 - 6, 4, 2)
    assert (np.diff(arrays.cells[:, 0]) >= 0).all()
    at = {tuple(cell): i for i, cell in enumerate(arrays.cells)}
    assert arrays.surface[at[5, 0]].tolist() == [1, 0, 1, 0]          # ground before the step
    assert arrays.surface[at[6, 0]].tolist() == [0, 0, 1, 0]          # buried under the step
    assert arrays.surface[at[6, 1]].tolist() == [1, 0, 0, 1]          # the step's face
    np.testing.assert_array_equal(arrays.corners[at[6, 1], 0], [0.6000000000000001, 0.2])
    wall = WALL.arrays()
    assert wall.surface[[i for i, c in enumerate(wall.cells) if tuple(c) == (5, 1)][0]].tolist() \
        == [0, 1, 1, 1]                                               # on the ground, unconnected
    with pytest.raises(ValueError):
        FixedObject(-1, 0, ((1,),))
    with pytest.raises(ValueError):
        FixedObject(0, 0, ((0, 0),))


def test_wall_stops_a_walking_robot():
    """On flat ground the robot walks past x = 0.5; a wall there holds every point back (up to
    the contact offset), while the same episode before the robot reaches it is bit-identical."""
    flat = _episode(WALKER)["positions"][0]
    walled = _episode(Walker(terrain=WALL))["positions"][0]
    assert np.nanmax(flat[..., 0]) > WALL_X + 0.3
    assert np.nanmax(walled[..., 0]) < WALL_X + 0.01
    differ = np.flatnonzero(~np.all((flat == walled) | np.isnan(flat), axis=(1, 2)))
    assert differ[0] > 5 and np.nanmax(flat[differ[0], :, 0]) > WALL_X - 0.05


def test_step_changes_the_trajectory_only_once_reached():
    """Steps made of one object (interior sides inside the terrain): identical to flat ground
    until the robot reaches the step, then different."""
    flat = _episode(WALKER)
    stepped = _episode(Walker(terrain=STEP))
    a, b = flat["positions"][0], stepped["positions"][0]
    differ = np.flatnonzero(~np.all((a == b) | np.isnan(a), axis=(1, 2)))
    assert len(differ) and differ[0] > 20
    assert np.nanmax(a[differ[0], :, 0]) > 6 * VOXEL_SIZE - 0.05
    assert flat["fitness"][0] != stepped["fitness"][0]


def test_second_task_scores_the_same_episode_differently():
    """A Jumper run equals the Walker run in motion (the task never reaches the physics), its
    fitness differs, and it equals the tally recomputed by hand from the recorded positions."""
    bodies = [BODY, [[3, 3, 3], [3, 3, 3], [3, 3, 3]]]
    walk = _episode(WALKER, bodies, 20)
    jump = _episode(Jumper(), bodies, 20)
    np.testing.assert_array_equal(walk["positions"], jump["positions"])
    assert (walk["fitness"] != jump["fitness"]).all()
    for i in range(len(bodies)):
        y = jump["positions"][i, :, :, 1]
        n = int((~np.isnan(y[0])).sum())
        com_y = [sum(y[t, p] for p in range(n)) / n for t in range(len(y))]   # EvoGym's mean
        best, fitness = com_y[0], 0.0
        for t in range(1, len(y)):
            fitness += max(best, com_y[t]) - best
            best = max(best, com_y[t])
            if t % walker.ACTION_REPEAT == 0:
                fitness -= walker.CONTROL_PENALTY
        assert jump["fitness"][i] == fitness
        np.testing.assert_allclose(fitness, max(com_y) - com_y[0] - 20 * walker.CONTROL_PENALTY,
                                   rtol=0, atol=1e-12)


def test_gym_env_runs_a_task_on_a_terrain():
    """The Gymnasium env takes the task (and with it the terrain): its rewards are the
    evaluator's, bit for bit."""
    actions = GAIT[:4]
    ref = voxtaichi.rollout_open_loop(np.array([BODY]), actions[None], task=Jumper(WALL))
    env = WalkerEnv(BODY, task=Jumper(WALL))
    env.reset()
    rewards = [env.step(actions[t // walker.ACTION_REPEAT, env.actuator_cells])[1]
               for t in range(4 * walker.ACTION_REPEAT)]
    np.testing.assert_array_equal(rewards, ref["rewards"][0])
    env.reset()
    assert env.step(actions[0, env.actuator_cells])[1] == ref["rewards"][0, 0]


def test_differentiable_driver_follows_the_terrain():
    """The autodiff driver reads the same terrain arrays: against a wall touching the robot,
    its trajectory is the forward driver's bit for bit."""
    from voxtaichi.bodies import compile_bodies
    from voxtaichi.physics.cache import thread_cache

    touching = FLAT.plus(FixedObject.box(4, 1, 1, 4))
    sim = thread_cache().diff_simulator(compile_bodies(np.array([BODY])), walker.ACTION_REPEAT,
                                        terrain=touching)
    cells = sim.bodies.actuator_cells[0]
    actions = GAIT[:2, cells[cells >= 0]][:, None]
    state = sim.initial_state()
    for action in actions:
        fast, diff = sim.forward_fast(*state, action), sim.forward(*state, action)
        for a, b in zip(fast, diff):
            np.testing.assert_array_equal(a, b)
        state = (fast[0][:, -1], fast[1], fast[2])
    touched = sim.forward_fast(*sim.initial_state(), actions[0])[0]
    sim.set_terrain(FLAT)
    assert not np.array_equal(sim.forward_fast(*sim.initial_state(), actions[0])[0], touched)
