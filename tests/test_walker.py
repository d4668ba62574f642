"""The Walker-v0 task (voxtaichi.tasks.walker): one implementation for NumPy and torch."""

import numpy as np
import pytest
import torch

import voxtaichi
from conftest import DATA
from voxtaichi.tasks import Episodes, arrays, walker

UNSTABLE = np.load(DATA / "oracle_unstable.npz")   # self-collides: unstable at env step 34


def test_fitness_is_distance_minus_penalty_plus_bonuses():
    rng = np.random.default_rng(0)
    bodies = np.array([[[3, 3, 3], [3, 0, 3], [3, 0, 3]], [[4, 4, 4], [4, 1, 4], [2, 0, 2]],
                       UNSTABLE["body"]])
    actions = rng.uniform(0.6, 1.6, (3, 20, 9))
    actions[2] = UNSTABLE["actions"][:20]
    out = voxtaichi.rollout_open_loop(bodies, actions)
    terms = walker.fitness_terms(out["positions"], out["env_steps"], out["done_at"])
    assert terms["unstable_penalty"].tolist() == [0.0, 0.0, walker.UNSTABLE_PENALTY]
    assert terms["control_steps"].tolist() == [20, 20, 7]          # unstable in control step 7
    rebuilt = (terms["distance"] - terms["control_penalty"] + terms["goal_bonus"]
               - terms["unstable_penalty"])
    np.testing.assert_allclose(rebuilt, out["fitness"], rtol=0, atol=1e-12)


def test_goal_bonus_from_reported_positions():
    """Synthetic episode: the COM jumps past the goal line at env step 2."""
    positions = np.full((1, 4, 5, 2), np.nan)
    positions[0, :3, :4] = np.array([0.2, 0.0]) + np.array([[[0.0, 0.0]], [[0.1, 0.0]],
                                                             [[walker.GOAL_X, 0.0]]])
    terms = walker.fitness_terms(positions, np.array([2]), np.array([2]))
    assert terms["goal_bonus"].tolist() == [walker.GOAL_BONUS]
    assert terms["unstable_penalty"].tolist() == [0.0]
    np.testing.assert_allclose(terms["distance"], [walker.GOAL_X], atol=1e-12)


def test_episodes_on_numpy_and_torch_agree_bit_for_bit():
    rng = np.random.default_rng(1)
    n_points = np.array([16, 12, 9])
    start = rng.normal(size=(3, 16, 2))
    steps = start + np.cumsum(rng.normal(0, 0.05, (6, 3, 16, 2)), axis=0)
    completed = np.ones((6, 3), bool)
    completed[3, 1] = False                       # robot 1 unstable at step 3
    a, b = Episodes(walker.WALKER, start, n_points), Episodes(walker.WALKER, torch.from_numpy(start), n_points)
    for k in range(6):
        ra, live_a, end_a = a.step(steps[k], completed[k])
        rb, live_b, end_b = b.step(torch.from_numpy(steps[k]), completed[k])
        np.testing.assert_array_equal(ra, rb.numpy())
        assert live_a.tolist() == live_b.tolist() and end_a.tolist() == end_b.tolist()
        if k % 2:
            a.end_control_step(live_a, walker.CONTROL_PENALTY)
            b.end_control_step(live_b, walker.CONTROL_PENALTY)
    np.testing.assert_array_equal(a.fitness, b.fitness.numpy())
    assert a.live.tolist() == [True, False, True] and a.env_steps.tolist() == [6, 4, 6]
    obs = walker.observation(torch.from_numpy(start), torch.from_numpy(steps[0]), n_points, 34)
    np.testing.assert_array_equal(obs.numpy(), walker.observation(start, steps[0], n_points, 34))
    assert walker.observation_dim(16) == walker.grid_observation_dim((3, 3)) == 34


def test_namespace_refuses_other_arrays():
    with pytest.raises(TypeError, match="NumPy array or a torch tensor"):
        arrays.namespace([[0.0, 0.0]])
