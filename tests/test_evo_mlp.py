"""evo.mlp: sizes, PyTorch-style initialisation, the NumPy forward pass and its torch twin."""

import numpy as np
import pytest
import torch

from evo import mlp
from voxtaichi.mlp import mlp_dims, mlp_forward
from voxtaichi.physics.constants import ACTION_LOW


@pytest.mark.parametrize("grid, sizes", [("3x3", (34, 32, 9, 1417)), ((2, 2), (20, 32, 4, 804)),
                                         ("2x3", (26, 32, 6, 1062)), ("1x1", (10, 32, 1, 385))])
def test_mlp_dims(grid, sizes):
    d = mlp_dims(grid)
    assert (d.obs_dim, d.hidden_dim, d.action_dim, d.n_params) == sizes
    assert sum(int(np.prod(s)) for s in d.shapes) == d.n_params


def test_bad_grid_raises():
    with pytest.raises(ValueError):
        mlp_dims("6x6")


def test_layout_matches_nn_linear_parameter_order():
    d = mlp_dims("3x3")
    ref = torch.nn.Sequential(torch.nn.Linear(34, 32), torch.nn.ReLU(), torch.nn.Linear(32, 9)).double()
    flat = torch.nn.utils.parameters_to_vector(ref.parameters()).detach().numpy()
    w1, b1, w2, b2 = d.split(flat[None])
    np.testing.assert_array_equal(w1[0], ref[0].weight.detach().numpy())
    np.testing.assert_array_equal(b1[0], ref[0].bias.detach().numpy())
    np.testing.assert_array_equal(w2[0], ref[2].weight.detach().numpy())
    np.testing.assert_array_equal(b2[0], ref[2].bias.detach().numpy())
    module = mlp.to_torch(flat, "3x3")
    assert [tuple(p.shape) for p in module.parameters()] == [(32, 34), (32,), (9, 32), (9,)]
    np.testing.assert_array_equal(mlp.from_torch(module), flat)


def test_init_matches_nn_linear_bounds_and_is_row_major():
    d = mlp_dims("3x3")
    w = mlp.init_weights(np.random.default_rng(0), 400, "3x3")
    assert w.shape == (400, 1417) and w.dtype == np.float64
    w1, b1, w2, b2 = d.split(w)
    for part, fan_in in ((w1, 34), (b1, 34), (w2, 32), (b2, 32)):
        bound = 1 / np.sqrt(fan_in)
        assert np.abs(part).max() <= bound
        assert np.abs(part).max() > 0.99 * bound  # fills the whole interval
        assert abs(part.mean()) < 0.1 * bound
    a = mlp.init_weights(np.random.default_rng(5), 3, "2x2")
    rng = np.random.default_rng(5)
    b = np.concatenate([mlp.init_weights(rng, 1, "2x2") for _ in range(3)])
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("grid", ["3x3", "2x3", "1x2"])
def test_numpy_forward_agrees_with_torch(grid):
    rng = np.random.default_rng(1)
    d = mlp_dims(grid)
    w = mlp.init_weights(rng, 5, grid) * 3.0
    obs = rng.normal(size=(5, d.obs_dim))
    actions = ACTION_LOW + mlp_forward(w, obs, grid)
    assert actions.shape == (5, d.action_dim)
    assert np.all((actions > 0.6) & (actions < 1.6))
    for i in range(5):
        ref = mlp.to_torch(w[i], grid)(torch.from_numpy(obs[i])).detach().numpy()
        np.testing.assert_allclose(actions[i], ref, rtol=0, atol=1e-12)


def test_torch_module_is_differentiable():
    w = mlp.init_weights(np.random.default_rng(3), 1, "2x2")[0]
    module = mlp.to_torch(w, "2x2")
    module(torch.ones(20, dtype=torch.float64)).sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in module.parameters())


def test_forward_rejects_mismatched_shapes():
    w = mlp.init_weights(np.random.default_rng(0), 2, "3x3")
    with pytest.raises(ValueError):
        mlp_forward(w, np.zeros((3, 34)), "3x3")
    with pytest.raises(ValueError):
        mlp_forward(w, np.zeros((2, 33)), "3x3")
    with pytest.raises(ValueError):
        mlp_forward(w[:, :-1], np.zeros((2, 34)), "3x3")
    with pytest.raises(ValueError):
        mlp.to_torch(w[0, :-1], "3x3")


def _own_network(weights, body):
    """The body's own nn.Sequential (2 + 2 * points inputs, one output per actuator) built from
    the used entries of a padded controller."""
    import torch

    from voxtaichi.bodies import compile_body

    n_in = 2 + 2 * compile_body(body).n_points
    actuators = np.flatnonzero(np.isin(body.reshape(-1), (3, 4)))
    w1, b1, w2, b2 = mlp_dims("3x3").split(weights[None])
    net = torch.nn.Sequential(torch.nn.Linear(n_in, 32), torch.nn.ReLU(),
                              torch.nn.Linear(32, len(actuators))).double()
    with torch.no_grad():
        net[0].weight.copy_(torch.from_numpy(w1[0][:, :n_in]))
        net[0].bias.copy_(torch.from_numpy(b1[0]))
        net[2].weight.copy_(torch.from_numpy(w2[0][actuators]))
        net[2].bias.copy_(torch.from_numpy(b2[0][actuators]))
    return net, n_in, actuators


@pytest.mark.parametrize("body", [[[3, 3, 3], [3, 0, 3], [3, 0, 3]],
                                  [[0, 0, 0], [0, 0, 0], [3, 4, 3]],
                                  [[0, 1, 0], [3, 2, 4], [4, 0, 3]]])
def test_padded_controller_equals_the_bodys_own_network(body):
    import torch

    from evo.mlp import body_init_bounds, body_used_mask
    from voxtaichi.mlp import mlp_forward

    body = np.array(body)
    rng = np.random.default_rng(2)
    weights = rng.uniform(-1, 1, 1417) * body_used_mask(body)
    net, n_in, actuators = _own_network(weights, body)
    obs = rng.normal(size=(50, n_in))
    padded = np.zeros((50, 34))
    padded[:, :n_in] = obs
    ours = 0.6 + mlp_forward(np.repeat(weights[None], 50, axis=0), padded, (3, 3))[:, actuators]
    theirs = 0.6 + torch.sigmoid(net(torch.from_numpy(obs))).detach().numpy()
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-14)
    # the unused weights cannot change the actions
    noisy = weights + rng.normal(size=1417) * ~body_used_mask(body)
    again = 0.6 + mlp_forward(np.repeat(noisy[None], 50, axis=0), padded, (3, 3))[:, actuators]
    np.testing.assert_array_equal(again, ours)
    # init: the used weights are distributed as nn.Linear's for the body's own sizes
    from scipy import stats

    bound = body_init_bounds(body)
    draws = rng.uniform(-bound, bound, size=(200, 1417))
    net_w1 = []
    torch.manual_seed(0)
    for _ in range(200):
        net_w1.append(torch.nn.Linear(n_in, 32).weight.detach().numpy().ravel())
    w1_ours = draws[:, :32 * 34].reshape(200, 32, 34)[:, :, :n_in].ravel()
    assert stats.ks_2samp(w1_ours, np.concatenate(net_w1)).pvalue > 0.01
    assert np.isclose(np.abs(w1_ours).max(), 1 / np.sqrt(n_in), rtol=1e-3)
    b2 = draws[:, -9:][:, actuators].ravel()
    assert np.isclose(np.abs(b2).max(), 1 / np.sqrt(32), rtol=1e-2)
    assert np.all(draws[:, ~body_used_mask(body)] == 0)
