"""The paper's controller for evolution: PyTorch-style init and a torch twin.

The flat layout, sizes (``MLPDims``, ``mlp_dims``, ``HIDDEN_DIM``) and forward pass are the
simulator's (``voxtaichi.mlp``): ``W1`` (hidden x obs, row-major), ``b1``, ``W2`` (cells x
hidden, row-major), ``b2``, i.e. the order of ``torch.nn.utils.parameters_to_vector`` over two
``nn.Linear`` layers, and ``action = ACTION_LOW + sigmoid(W2 @ relu(W1 @ obs + b1) + b2)`` in
(0.6, 1.6). This module adds what evolution needs on top: initialisation, and a torch module
with the same layout.
"""

from __future__ import annotations

import functools

import numpy as np

from voxtaichi.mlp import HIDDEN_DIM, MLPDims, mlp_dims
from voxtaichi.morphology import ACTUATORS, grid_shape
from voxtaichi.physics.constants import ACTION_LOW


def grid_name(grid) -> str:
    """Canonical text of a grid, e.g. "3x3" for (3, 3) or " 3X3 "."""
    n_rows, n_cols = grid_shape(grid)
    return f"{n_rows}x{n_cols}"


@functools.cache
def init_bounds(dims: MLPDims) -> np.ndarray:
    """Per-parameter init bound 1/sqrt(fan_in) as read-only float64 (n_params,), nn.Linear's."""
    bound = _layer_bounds(dims, dims.fan_ins)
    bound.setflags(write=False)
    return bound


def init_weights(rng: np.random.Generator, n: int, grid, hidden_dim: int = HIDDEN_DIM,
                 task: str | None = None) -> np.ndarray:
    """Draws controllers the way PyTorch's nn.Linear initialises itself.

    Every weight and bias of a layer is U(-1/sqrt(fan_in), 1/sqrt(fan_in)) (nn.Linear's
    kaiming_uniform(a=sqrt(5)) bound equals this). Draws are row-major, one row per
    controller, so drawing n rows equals drawing 1 row n times from the same generator.

    Args:
        rng: the generator to draw from (advanced in place).
        n: number of controllers.
        grid: "RxC" text or an (R, C) pair.
        hidden_dim: hidden width.
        task: the task's name (default Walker-v0): its observation is the input.

    Returns:
        float64 array of shape (n, n_params).
    """
    bound = init_bounds(_dims_cached(grid if isinstance(grid, str) else tuple(grid), hidden_dim,
                                     task))
    return rng.uniform(-bound, bound, size=(n, len(bound)))


def _layer_bounds(dims: MLPDims, fan_ins) -> np.ndarray:
    """1/sqrt(fan_in) for every parameter of W1, b1, W2, b2, in flat order: float64 (n_params,)."""
    return np.concatenate([np.full(int(np.prod(s)), 1.0 / np.sqrt(f))
                           for s, f in zip(dims.shapes, fan_ins)])


def _own_network(body, hidden_dim: int, task: str | None) -> tuple[MLPDims, np.ndarray, np.ndarray]:
    """(padded sizes, bool (obs_dim,) the body's own inputs, bool (cells,) actuator cells)."""
    from voxtaichi.bodies import compile_body
    from voxtaichi.tasks.suite import DEFAULT_TASK, get_task

    body = np.asarray(body)
    dims = _dims_cached(tuple(body.shape), hidden_dim, task)
    inputs = get_task(task or DEFAULT_TASK).observation_mask(compile_body(body).n_points, dims.obs_dim)
    return dims, inputs, np.isin(body.reshape(-1), ACTUATORS)


def body_used_mask(body, hidden_dim: int = HIDDEN_DIM, task: str | None = None) -> np.ndarray:
    """Which padded weights a body's own network has: bool (n_params,).

    The paper's landscape trainer gives each body an MLP sized for it (``brain.CENTRALIZED``):
    inputs 2 + 2 * (the body's point count), one output per actuator. In the padded layout
    that network is W1's first 2 + 2 * points columns (the rest of the observation is
    zero padding), all of b1, and the W2 rows and b2 entries of the cells holding actuators
    (row-major, the order EvoGym applies actions in). The other weights never affect the
    actions.

    On tasks with more sensors than Walker-v0's, the body's inputs are its task observation's
    entries (`voxtaichi.tasks.suite.EvoGymTask.observation_mask`).

    Args:
        body: int (R, C) EvoGym material codes.
        hidden_dim: hidden width.
        task: the task's name (default Walker-v0).
    """
    dims, inputs, actuator_cells = _own_network(body, hidden_dim, task)
    w1 = np.repeat(inputs[None, :], dims.hidden_dim, axis=0)
    b1 = np.ones(dims.hidden_dim, bool)
    w2 = np.repeat(actuator_cells[:, None], dims.hidden_dim, axis=1)
    return np.concatenate([w1.reshape(-1), b1, w2.reshape(-1), actuator_cells])


def body_init_bounds(body, hidden_dim: int = HIDDEN_DIM, task: str | None = None) -> np.ndarray:
    """nn.Linear init bounds of a body's own network, in the padded layout: float64 (n_params,).

    W1 and b1 get 1/sqrt(2 + 2 * points) (the body's own fan-in), W2 and b2 1/sqrt(hidden);
    weights outside the body's network get 0, so they are drawn as exactly 0.
    """
    dims, inputs, _ = _own_network(body, hidden_dim, task)
    n_inputs = int(inputs.sum())
    bound = _layer_bounds(dims, (n_inputs, n_inputs, dims.hidden_dim, dims.hidden_dim))
    return np.where(body_used_mask(body, hidden_dim, task), bound, 0.0)


@functools.lru_cache(maxsize=64)
def _dims_cached(grid, hidden_dim: int, task: str | None = None) -> MLPDims:
    return mlp_dims(grid, hidden_dim, task)


@functools.cache
def _torch_class():
    """Builds the torch module class on first use, so importing evo.mlp never imports torch."""
    import torch
    from torch import nn

    class MLPController(nn.Module):
        """The controller as a torch module: hidden and out are nn.Linear, in flat-vector order."""

        def __init__(self, dims: MLPDims):
            super().__init__()
            self.dims = dims
            self.hidden = nn.Linear(dims.obs_dim, dims.hidden_dim)
            self.out = nn.Linear(dims.hidden_dim, dims.action_dim)

        def forward(self, obs):
            """Maps obs (..., obs_dim) to actions (..., action_dim) in (0.6, 1.6)."""
            return ACTION_LOW + torch.sigmoid(self.out(torch.relu(self.hidden(obs))))

    return MLPController


def to_torch(weights: np.ndarray, grid, hidden_dim: int = HIDDEN_DIM, dtype=None, task=None):
    """Builds a torch module holding one flat controller, for gradient-based work.

    Args:
        weights: float array of shape (n_params,).
        grid: "RxC" text or an (R, C) pair.
        hidden_dim: hidden width.
        dtype: torch dtype of the parameters (default torch.float64).

    Returns:
        A torch.nn.Module whose ``parameters()`` are, in order, W1, b1, W2, b2 (so
        ``parameters_to_vector`` gives back ``weights``) and whose forward equals the
        simulator's controller (``ACTION_LOW + voxtaichi.mlp.mlp_forward``).

    Raises:
        ValueError: if weights has the wrong length.
    """
    import torch
    from torch.nn.utils import vector_to_parameters

    dims = mlp_dims(grid, hidden_dim, task)
    weights = np.asarray(weights, np.float64)
    if weights.shape != (dims.n_params,):
        raise ValueError(f"weights must have shape ({dims.n_params},), got {weights.shape}")
    module = _torch_class()(dims).to(torch.float64 if dtype is None else dtype)
    with torch.no_grad():
        vector_to_parameters(torch.as_tensor(weights, dtype=module.hidden.weight.dtype),
                             module.parameters())
    return module


def from_torch(module) -> np.ndarray:
    """Flattens a module's parameters (in ``parameters()`` order) to float64 (n_params,)."""
    from torch.nn.utils import parameters_to_vector

    return parameters_to_vector(module.parameters()).detach().cpu().double().numpy()
