"""The paper's controller: an MLP from a task's observation to one action per grid cell.

Layout of the flat parameter vector (PyTorch `nn.Linear` order): W1 [hidden, obs] row-major,
b1 [hidden], W2 [cells, hidden] row-major, b2 [cells]. For 3x3 grids: 34 -> 32 -> 9, 1417
parameters on Walker-v0. The observation is the task's, padded to the grid's full point count
(`voxtaichi.tasks.Task.observation_dim`; 34 wide for 3x3 on Walker-v0), and the action is ACTION_LOW + sigmoid(output), inside the action range [0.6, 1.6].
"""

from __future__ import annotations

import dataclasses

import numpy as np

from voxtaichi.morphology import grid_shape
from voxtaichi.portable import batched_matvec, sigmoid
from voxtaichi.bodies import grid_capacity

HIDDEN_DIM = 32


@dataclasses.dataclass(frozen=True)
class MLPDims:
    """Layer widths of the controller for one grid.

    Attributes:
        grid: (R, C).
        obs_dim: observation width: the task's observation of a full grid's points (Walker-v0:
            2 + 2 * (R + 1) * (C + 1), COM velocity plus every point relative to the COM).
        hidden_dim: hidden width (32 in the paper).
        action_dim: one action per grid cell, R * C.
        n_params: length of one flat weight vector (1417 for 3x3).
    """

    grid: tuple[int, int]
    obs_dim: int
    hidden_dim: int
    action_dim: int
    n_params: int

    @property
    def shapes(self) -> tuple[tuple[int, ...], ...]:
        """Shapes of W1, b1, W2, b2, in flat-vector order."""
        h, o, a = self.hidden_dim, self.obs_dim, self.action_dim
        return (h, o), (h,), (a, h), (a,)

    @property
    def fan_ins(self) -> tuple[int, ...]:
        """fan_in of the layer each of W1, b1, W2, b2 belongs to."""
        return self.obs_dim, self.obs_dim, self.hidden_dim, self.hidden_dim

    def split(self, weights: np.ndarray) -> tuple[np.ndarray, ...]:
        """Views (W1 [N, hidden, obs], b1 [N, hidden], W2 [N, cells, hidden], b2 [N, cells]).

        Args:
            weights: float [N, n_params].

        Raises:
            ValueError: if the last axis is not n_params long.
        """
        weights = np.asarray(weights)
        if weights.shape[-1] != self.n_params:
            raise ValueError(f"expected {self.n_params} weights for grid {self.grid}, got "
                             f"{weights.shape[-1]}")
        n, (h, o, a) = weights.shape[0], (self.hidden_dim, self.obs_dim, self.action_dim)
        i = h * o
        w1 = weights[:, :i].reshape(n, h, o)
        b1 = weights[:, i:i + h]
        i += h
        w2 = weights[:, i:i + a * h].reshape(n, a, h)
        b2 = weights[:, i + a * h:]
        return w1, b1, w2, b2


def mlp_dims(grid, hidden_dim: int = HIDDEN_DIM, task=None) -> MLPDims:
    """Controller sizes for robots on a grid, for a task.

    Args:
        grid: "RxC" text or an (R, C) pair.
        hidden_dim: hidden width.
        task: a task or its name (default Walker-v0): its observation sets the input width.

    Returns:
        The MLPDims; for "3x3" on Walker-v0: obs_dim 34, hidden_dim 32, action_dim 9,
        n_params 1417 (UpStepper-v0: obs_dim 46, 1801 parameters).

    Raises:
        ValueError: if the grid is malformed or out of range, or the task is unknown.
    """
    from voxtaichi.tasks.suite import DEFAULT_TASK, get_task

    rows, cols = grid_shape(grid)
    task = get_task(DEFAULT_TASK if task is None else task)
    obs_dim, n_out = task.observation_dim(grid_capacity((rows, cols))[0]), rows * cols
    return MLPDims((rows, cols), obs_dim, hidden_dim, n_out,
                   hidden_dim * obs_dim + hidden_dim + n_out * hidden_dim + n_out)


class MLPBatch:
    """N controllers laid out once for the portable forward pass (`voxtaichi.portable`).

    Called once per control step of an episode batch, so the weights are transposed to the
    layout `batched_matvec` sums in (reduced axis first, contiguous) once per batch, not
    once per step. The forward pass rounds the same on every CPU: fixed-order sums of
    products and a sigmoid made of correctly rounded operations.
    """

    def __init__(self, weights: np.ndarray, grid, hidden_dim: int = HIDDEN_DIM, task=None):
        dims = mlp_dims(grid, hidden_dim, task)
        w1, b1, w2, b2 = dims.split(np.asarray(weights, np.float64))
        self._obs_shape = (w1.shape[0], dims.obs_dim)
        self._w1 = np.ascontiguousarray(np.moveaxis(w1, 2, 0))
        self._w2 = np.ascontiguousarray(np.moveaxis(w2, 2, 0))
        self._b1, self._b2 = b1, b2

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """sigmoid(W2 relu(W1 obs + b1) + b2): float64 [N, cells] in (0, 1).

        Raises:
            ValueError: if obs is not [N, obs_dim] for these N controllers.
        """
        obs = np.asarray(obs, np.float64)
        if obs.shape != self._obs_shape:
            raise ValueError(f"expected observations of shape {self._obs_shape}, got {obs.shape}")
        pre = batched_matvec(self._w1, obs) + self._b1
        hidden = np.where(pre > 0.0, pre, 0.0)
        return sigmoid(batched_matvec(self._w2, hidden) + self._b2)


def mlp_forward(weights: np.ndarray, obs: np.ndarray, grid,
                hidden_dim: int = HIDDEN_DIM, task=None) -> np.ndarray:
    """sigmoid(W2 relu(W1 obs + b1) + b2) for each robot: float [N, cells] in (0, 1).

    Args:
        weights: float64 [N, W] flat parameters, one controller per robot.
        obs: float64 [N, obs_dim] padded observations.
        task: the task (default Walker-v0), which sets the input width.
    """
    return MLPBatch(weights, grid, hidden_dim, task=task)(obs)
