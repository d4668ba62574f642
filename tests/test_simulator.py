"""Simulator behaviour beyond the recordings: batching, termination, precision, bad input."""

import numpy as np
import pytest

import voxtaichi
from voxtaichi.bodies import compile_bodies, compile_body
from voxtaichi.morphology import InvalidBodyError, bodies_from_ids, enumerate_viable
from voxtaichi.physics.simulator import STOPPED, UNSTABLE, Simulator
from voxtaichi.physics.cache import thread_cache
from voxtaichi.tasks import walker

WALKER = np.array([[3, 3, 3], [3, 0, 3], [3, 0, 3]])


def _random_batch(n, seed=0, n_ctrl=20):
    rng = np.random.default_rng(seed)
    bodies = bodies_from_ids(rng.choice(enumerate_viable((3, 3)), n), (3, 3))
    actions = np.where(rng.random((n, n_ctrl, 9)) < 0.5, 0.6, 1.6)
    return bodies, actions


def test_compiled_counts_match_evogym_structure():
    cb = compile_body(np.full((3, 3), 3))
    assert (cb.n_points, cb.n_springs, cb.n_voxels, cb.n_actuators) == (16, 42, 9, 9)
    assert len(cb.surface_voxels) == 8                  # the centre voxel is interior
    # two voxels touching only at a corner get separate, coincident points
    ring = compile_body(np.array([[3, 3, 3], [3, 0, 3], [0, 3, 3]]))
    left, bottom = 3, 5                                  # voxels at (1, 0) and (2, 1)
    br_of_left, tl_of_bottom = ring.voxel_corners[left, 2], ring.voxel_corners[bottom, 0]
    assert br_of_left != tl_of_bottom
    np.testing.assert_array_equal(ring.positions[br_of_left], ring.positions[tl_of_bottom])


def test_batch_invariance():
    """A robot's trajectory is bit-identical alone, in a batch, and at another slot."""
    bodies, actions = _random_batch(12, seed=1)
    together = voxtaichi.rollout_open_loop(bodies, actions)
    order = np.arange(12)[::-1]
    reversed_ = voxtaichi.rollout_open_loop(bodies[order], actions[order])
    alone = voxtaichi.rollout_open_loop(bodies[3:4], actions[3:4])
    np.testing.assert_array_equal(together["positions"][order], reversed_["positions"])
    np.testing.assert_array_equal(together["positions"][3], alone["positions"][0])
    np.testing.assert_array_equal(together["fitness"][3], alone["fitness"][0])


def test_fitness_is_rewards_minus_control_penalty():
    bodies, actions = _random_batch(4, seed=2)
    out = voxtaichi.rollout_open_loop(bodies, actions)
    n_ctrl = actions.shape[1]
    executed = -(-out["env_steps"] // 5)
    np.testing.assert_allclose(out["fitness"], np.nansum(out["rewards"], axis=1) - 0.05 * executed,
                               atol=1e-12)
    assert out["rewards"].shape == (4, n_ctrl * 5)
    finished = out["done_at"] < 0
    assert (out["env_steps"][finished] == n_ctrl * 5).all()
    assert (out["env_steps"][~finished] == out["done_at"][~finished]).all()


def test_non_finite_robot_ends_unstable_without_disturbing_others():
    bodies, actions = _random_batch(3, seed=3)
    batch = compile_bodies(bodies)
    reference = Simulator.for_bodies(batch, max_steps_per_call=5)
    reference.set_actions(actions[:, 0, :9][:, :reference.n_actions])
    expected = reference.step(5)
    sim = Simulator.for_bodies(batch, max_steps_per_call=5)
    state = sim.get_state()
    state["state"][1, 0, 0] = np.nan          # robot 1, internal positions, point 0
    sim.set_state(state)
    sim.set_actions(actions[:, 0, :9][:, :sim.n_actions])
    history = sim.step(5)
    status, time = sim.status_and_time()
    assert status[1] == UNSTABLE and time[1] == 0
    np.testing.assert_array_equal(history[[0, 2]], expected[[0, 2]])
    np.testing.assert_array_equal(history[1], np.repeat(batch.positions[1:2], 5, axis=0))


def test_stopped_robot_stops_changing():
    bodies, actions = _random_batch(2, seed=4)
    sim = thread_cache().simulator(compile_bodies(bodies))
    sim.set_actions(actions[:, 0])
    sim.step(5)
    sim.stop(np.array([True, False]))
    before = sim.stored()[0].copy()
    sim.step(5)
    after = sim.stored()[0]
    np.testing.assert_array_equal(before[0], after[0])
    assert not np.array_equal(before[1], after[1])
    assert sim.status_and_time()[0][0] == STOPPED


def test_step_rewards_goal_and_instability():
    reward, terminated, reached = walker.step_rewards(
        np.array([1.0, 9.85, 2.0]), np.array([1.2, 9.95, 2.0]), np.array([False, False, True]))
    np.testing.assert_allclose(reward, [0.2, 1.1, -3.0])
    assert terminated.tolist() == [False, True, True]
    assert reached.tolist() == [False, True, False]


def test_f32_runs_and_stays_close_early():
    """f32 differs from the first contact kick on (the initial 2.8e-17 overlap with the ground
    rounds differently), but short episodes stay close."""
    bodies, actions = _random_batch(4, seed=5, n_ctrl=4)
    f64 = voxtaichi.rollout_open_loop(bodies, actions)
    f32 = voxtaichi.rollout_open_loop(bodies, actions, precision="f32")
    assert np.isfinite(f32["fitness"]).all()
    assert np.nanmax(np.abs(f32["positions"][:, :6] - f64["positions"][:, :6])) < 2e-2
    assert np.abs(f32["fitness"] - f64["fitness"]).max() < 0.05


@pytest.mark.parametrize("body, rule", [
    (np.array([[3, 0, 3], [0, 0, 0], [3, 0, 3]]), "connected"),
    (np.array([[3, 3, 1], [1, 1, 1], [1, 1, 1]]), "actuator"),
    (np.array([[3, 3, 3], [3, 9, 3], [3, 3, 3]]), "0..4"),
])
def test_invalid_bodies_raise_clear_errors(body, rule):
    with pytest.raises(InvalidBodyError, match=rule):
        voxtaichi.rollout_open_loop(body[None], np.ones((1, 2, 9)))


def test_bad_shapes_raise_clear_errors():
    with pytest.raises(ValueError, match="actions must have shape"):
        voxtaichi.rollout_open_loop(WALKER[None], np.ones((1, 2, 4)))
    with pytest.raises(ValueError, match="weights must have shape"):
        voxtaichi.evaluate_mlp(WALKER[None], np.zeros((1, 10)))
    with pytest.raises(ValueError, match="precision"):
        voxtaichi.rollout_open_loop(WALKER[None], np.ones((1, 2, 9)), precision="f16")


def test_unavailable_arch_is_refused_not_silently_replaced():
    import shutil
    if shutil.which("nvidia-smi"):
        pytest.skip("a CUDA GPU may be present")
    with pytest.raises(ValueError, match="not available"):
        voxtaichi.rollout_open_loop(WALKER[None], np.ones((1, 2, 9)), arch="cuda")
    out = voxtaichi.rollout_open_loop(WALKER[None], np.ones((1, 2, 9)))   # CPU works again
    assert np.isfinite(out["fitness"]).all()
