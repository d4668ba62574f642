"""The paper's controller: an MLP from the Walker observation to one action per grid cell.

Layout of the flat parameter vector (PyTorch `nn.Linear` order): W1 [hidden, obs] row-major,
b1 [hidden], W2 [cells, hidden] row-major, b2 [cells]. For 3x3 grids: 34 -> 32 -> 9, 1417
parameters. The observation has 2 + 2 * (points of the full grid) entries.
"""

from __future__ import annotations

import numpy as np

HIDDEN = 32


def mlp_dims(grid, hidden: int = HIDDEN) -> tuple[int, int, int, int]:
    """(obs_dim, hidden, n_out, n_weights) of the controller for bodies of `grid` (rows, cols)."""
    rows, cols = grid
    obs_dim = 2 + 2 * (rows + 1) * (cols + 1)
    n_out = rows * cols
    return obs_dim, hidden, n_out, hidden * obs_dim + hidden + n_out * hidden + n_out


def unflatten(weights: np.ndarray, grid, hidden: int = HIDDEN):
    """Views (W1 [N, h, obs], b1 [N, h], W2 [N, out, h], b2 [N, out]) of flat weights [N, W]."""
    obs_dim, hidden, n_out, n_weights = mlp_dims(grid, hidden)
    if weights.shape[-1] != n_weights:
        raise ValueError(f"expected {n_weights} weights for grid {grid}, got {weights.shape[-1]}")
    n = weights.shape[0]
    i = hidden * obs_dim
    w1 = weights[:, :i].reshape(n, hidden, obs_dim)
    b1 = weights[:, i:i + hidden]
    i += hidden
    w2 = weights[:, i:i + n_out * hidden].reshape(n, n_out, hidden)
    b2 = weights[:, i + n_out * hidden:]
    return w1, b1, w2, b2


def mlp_forward(weights: np.ndarray, obs: np.ndarray, grid, hidden: int = HIDDEN) -> np.ndarray:
    """sigmoid(W2 relu(W1 obs + b1) + b2) for each robot: float [N, cells] in (0, 1).

    Args:
        weights: float64 [N, W] flat parameters, one controller per robot.
        obs: float64 [N, obs_dim] padded observations.
    """
    w1, b1, w2, b2 = unflatten(weights, grid, hidden)
    h = np.maximum(np.einsum("nij,nj->ni", w1, obs) + b1, 0.0)
    z = np.einsum("nij,nj->ni", w2, h) + b2
    with np.errstate(over="ignore"):            # exp overflow is the sigmoid's limit 0
        return 1.0 / (1.0 + np.exp(-z))
