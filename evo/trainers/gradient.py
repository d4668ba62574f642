"""Gradient-based controller training through the differentiable simulator.

`train_gradient` trains one controller per body (the paper's MLP, or an open-loop action
sequence) with Adam on the episode's fitness, backpropagated through the physics
(`voxtaichi.autograd`: a gradient trainer's evaluator is the differentiable episode, so it
holds its simulator as the evaluators do). Its comparison with AFPO is `evo.grad_compare`.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np

from evo import mlp
from evo.trainers.afpo import morphology_rng
from voxtaichi.mlp import HIDDEN_DIM, MLPDims, mlp_dims
from voxtaichi.physics.constants import ACTION_HIGH, ACTION_LOW
from voxtaichi.tasks import walker
from voxtaichi.tasks.suite import DEFAULT_TASK
from voxtaichi.tasks.walker import ACTION_REPEAT

EXPLODING_NORM = 1e6    # gradient norms beyond this mean chaotic dynamics (docs/gradients.md,
                        # "Why: exploding gradients"): the clipped step is little better than noise


@dataclasses.dataclass(frozen=True)
class GradConfig:
    """Settings of gradient-based controller training.

    Attributes:
        iterations: Adam steps (one simulated training episode each).
        lr: Adam learning rate.
        horizon: env steps of a training episode (a multiple of 5; 500 is the paper's episode).
        clip_norm: each body's gradient is rescaled to at most this norm (0: no clipping).
        open_loop: train an open-loop action sequence (0.6 + sigmoid(theta), one row per
            control step) instead of the MLP controller.
        truncate: backpropagate through windows of this many control steps (0: whole episode).
        hidden_dim: MLP hidden width.
        init_scale: open loop: standard deviation of the initial theta.
        precision: "f64" or "f32".
    """

    iterations: int = 50
    lr: float = 0.01
    horizon: int = walker.MAX_ENV_STEPS
    clip_norm: float = 1.0
    open_loop: bool = False
    truncate: int = 0
    hidden_dim: int = HIDDEN_DIM
    init_scale: float = 1.0
    precision: str = "f64"

    def __post_init__(self):
        if self.iterations < 0 or self.horizon < ACTION_REPEAT or self.horizon % ACTION_REPEAT \
                or self.horizon > walker.MAX_ENV_STEPS or self.truncate < 0 or self.clip_norm < 0:
            raise ValueError(f"invalid GradConfig {self}: need iterations >= 0, horizon a multiple "
                             f"of {ACTION_REPEAT} in [{ACTION_REPEAT}, {walker.MAX_ENV_STEPS}], "
                             "truncate >= 0, clip_norm >= 0")
        if not self.lr > 0:
            raise ValueError(f"invalid GradConfig {self}: lr must be > 0")


@dataclasses.dataclass(frozen=True)
class GradResult:
    """Outcome of gradient training for M bodies.

    Attributes:
        morphology_ids: int64 (M,).
        fitness: float64 (iterations, M), training-episode fitness before each Adam step.
        env_steps: int64 (iterations, M), env steps simulated by each training episode.
        grad_norm: float64 (iterations, M), gradient norm before clipping.
        best_fitness: float64 (M,), best training fitness; best_params: float64 (M, W) its
            parameters (MLP weights in `evo.mlp` layout, or open-loop theta [M, K * A]).
        seconds: wall time.
    """

    morphology_ids: np.ndarray
    fitness: np.ndarray
    env_steps: np.ndarray
    grad_norm: np.ndarray
    best_fitness: np.ndarray
    best_params: np.ndarray
    seconds: float

    def to_dict(self) -> dict:
        """JSON-serialisable record (lists), e.g. for `python cli.py grad train --out`."""
        return {f.name: (v.tolist() if isinstance(v, np.ndarray) else v)
                for f in dataclasses.fields(self) for v in [getattr(self, f.name)]}


def mlp_policy(weights, dims: MLPDims, actuator_cells: np.ndarray, task=None):
    """A batched torch policy: robot i runs the MLP with flat weights[i] (the `evo.mlp`
    module, vmapped), and its per-cell outputs are gathered into actuator order."""
    import torch
    from torch.func import functional_call, vmap

    module = mlp.to_torch(np.zeros(dims.n_params), dims.grid, dims.hidden_dim, task=task)
    names = [name for name, _ in module.named_parameters()]
    offsets = np.cumsum([0] + [int(np.prod(s)) for s in dims.shapes])
    cells = torch.from_numpy(np.where(actuator_cells >= 0, actuator_cells, 0).astype(np.int64))

    def forward(flat, obs):
        params = {name: flat[lo:hi].reshape(shape)
                  for name, lo, hi, shape in zip(names, offsets[:-1], offsets[1:], dims.shapes)}
        return functional_call(module, params, (obs,))

    def policy(_k, obs):
        return torch.gather(vmap(forward)(weights, obs.to(weights.dtype)), 1, cells)

    return policy


def open_loop_policy(theta):
    """Open-loop actions 0.6 + sigmoid(theta[:, k]) for control step k; theta [M, K, A]."""
    import torch

    return lambda k, _obs: ACTION_LOW + torch.sigmoid(theta[:, k])


def open_loop_cell_actions(bodies: np.ndarray, theta: np.ndarray, horizon: int) -> np.ndarray:
    """Open-loop parameters (M, K * A) as `voxtaichi.rollout_open_loop` actions (M, K, R * C)."""
    import torch

    from voxtaichi.bodies import compile_bodies

    cells = compile_bodies(bodies).actuator_cells
    n_ctrl = horizon // ACTION_REPEAT
    theta = torch.from_numpy(np.asarray(theta, np.float64).reshape(len(bodies), n_ctrl, -1))
    policy = open_loop_policy(theta)
    actions = np.stack([policy(k, None).numpy() for k in range(n_ctrl)], axis=1)
    out = np.zeros((len(bodies), n_ctrl, cells.shape[1]))
    for m, row in enumerate(cells):
        used = row[row >= 0]
        out[m][:, used] = actions[m][:, :len(used)]
    return out


def open_loop_theta(bodies: np.ndarray, cell_actions: np.ndarray, margin: float = 1e-3) -> np.ndarray:
    """The inverse of `open_loop_cell_actions`: open-loop parameters (M, K * R * C) whose actions
    are `cell_actions` (M, K, R * C), each clipped to [0.6 + margin, 1.6 - margin] first (the
    sigmoid never reaches the bounds). Lets gradient training start from a known gait."""
    from voxtaichi.bodies import compile_bodies

    bodies = np.asarray(bodies)
    cell_actions = np.asarray(cell_actions, np.float64)
    n_cells = bodies.shape[1] * bodies.shape[2]
    if cell_actions.ndim != 3 or cell_actions.shape[0] != len(bodies) or cell_actions.shape[2] != n_cells:
        raise ValueError(f"cell_actions must have shape [M={len(bodies)}, K, {n_cells}], got {cell_actions.shape}")
    span = ACTION_HIGH - ACTION_LOW
    fraction = np.clip((cell_actions - ACTION_LOW) / span, margin / span, 1 - margin / span)
    logits = np.log(fraction) - np.log1p(-fraction)
    theta = np.zeros(cell_actions.shape)
    for m, row in enumerate(compile_bodies(bodies).actuator_cells):
        used = row[row >= 0]
        theta[m][:, :len(used)] = logits[m][:, used]
    return theta.reshape(len(bodies), -1)


def gait_start(bodies: np.ndarray, horizon: int, precision: str = "f64",
               task: str = DEFAULT_TASK) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop starting parameters: each body's best travelling wave (`voxtaichi.gaits`).

    Returns:
        (theta (M, K * R * C) for `train_gradient(init_params=...)`, the waves' fitness (M,)
        over full episodes, as `python cli.py screen` ranks them).
    """
    from voxtaichi.gaits import gait_family, screen_gaits, travelling_wave

    bodies = np.asarray(bodies)
    screened = screen_gaits(bodies, precision=precision, task=task)
    family = gait_family()
    waves = np.stack([travelling_wave(bodies.shape[1:], horizon // ACTION_REPEAT, **family[g])
                      for g in screened["gait"]])
    return open_loop_theta(bodies, waves), screened["fitness"]


def _diff_simulator(bodies: np.ndarray, precision: str, task=None):
    from voxtaichi.physics.cache import thread_cache
    from voxtaichi.scene import compile_for_task
    from voxtaichi.tasks.suite import DEFAULT_TASK, get_task

    task = get_task(task or DEFAULT_TASK)
    compiled = compile_for_task(bodies, task)
    return thread_cache().diff_simulator(compiled, ACTION_REPEAT, precision=precision)


def clip_per_body(grad, clip_norm: float):
    """Rescale each row (one body's gradient) to norm <= `clip_norm` (0: no limit), in place.

    A row whose norm overflowed to inf or NaN (a chaotic episode) is zeroed rather than
    rescaled, so one body's overflow never becomes NaN parameters. Returns the norms before
    clipping (torch, (M,)).
    """
    import torch

    with torch.no_grad():
        norms = grad.norm(dim=1)
        finite = torch.isfinite(norms)
        grad[~finite] = 0.0
        if clip_norm > 0:
            scale = torch.clamp(clip_norm / (norms + 1e-12), max=1.0)
            grad *= torch.where(finite, scale, torch.zeros_like(scale))[:, None]
    return norms


def exploding(grad_norm) -> np.ndarray:
    """Which gradient norms (before clipping) exploded: beyond EXPLODING_NORM, or not finite."""
    grad_norm = np.asarray(grad_norm, np.float64)
    return ~(grad_norm <= EXPLODING_NORM)


def train_gradient(bodies: np.ndarray, morphology_ids, *, seed: int, config: GradConfig = GradConfig(),
                   init_params: np.ndarray | None = None, env_step_budget=None,
                   callback: Callable[[dict], None] | None = None,
                   task: str | None = None) -> GradResult:
    """Trains one controller per body by gradient ascent on its episode fitness (on `task`,
    default Walker-v0).

    Each iteration simulates one training episode of `config.horizon` env steps per body,
    backpropagates its fitness to the parameters (through the observation, the MLP and the
    physics), rescales each body's gradient to at most `clip_norm` and takes an Adam step
    (a gradient that overflowed to inf or NaN is dropped: that body's step uses zero). Bodies
    are independent: each has its own parameters and its own clipping.

    Args:
        bodies: int (M, R, C), all on one grid.
        morphology_ids: int (M,); initial parameters are drawn from each morphology's own
            stream `evo.trainers.afpo.morphology_rng(seed, id)` (MLP: `evo.mlp.init_weights`).
        seed: run seed.
        config: training settings.
        init_params: optional float (M, W) starting parameters instead.
        env_step_budget: optional int (M,): stop before `config.iterations` once every body has
            simulated at least this many env steps; best_* then only count episodes within it.
        callback: called after every iteration with a dict (iteration, fitness (M,),
            env_steps (M,), grad_norm (M,), seconds).

    Returns:
        The GradResult.
    """
    import torch

    from voxtaichi import autograd

    bodies = np.asarray(bodies)
    ids = np.asarray(morphology_ids, np.int64).reshape(-1)
    if bodies.ndim != 3 or len(bodies) != len(ids):
        raise ValueError(f"need bodies (M, R, C) and M morphology ids, got {bodies.shape} and {len(ids)}")
    sim = _diff_simulator(bodies, config.precision, task)
    n_ctrl = config.horizon // ACTION_REPEAT
    dims = mlp_dims(bodies.shape[1:], config.hidden_dim, task)
    n_params = n_ctrl * sim.n_actions if config.open_loop else dims.n_params
    rngs = [morphology_rng(seed, i) for i in ids]
    if init_params is None:
        init_params = np.stack([r.normal(0.0, config.init_scale, n_params) if config.open_loop
                                else mlp.init_weights(r, 1, dims.grid, config.hidden_dim, task)[0]
                                for r in rngs])
    params = torch.tensor(np.asarray(init_params, np.float64).reshape(len(ids), n_params), requires_grad=True)
    if config.open_loop:
        policy = open_loop_policy(params.view(len(ids), n_ctrl, sim.n_actions))
    else:
        policy = mlp_policy(params, dims, sim.bodies.actuator_cells[:, :sim.n_actions], task)
    optimizer = torch.optim.Adam([params], lr=config.lr)
    shape = (config.iterations, len(ids))
    fitness, grad_norm = np.full(shape, np.nan), np.full(shape, np.nan)
    env_steps = np.zeros(shape, np.int64)
    best_fitness, best_params = np.full(len(ids), -np.inf), params.detach().numpy().copy()
    start = time.perf_counter()
    budget = None if env_step_budget is None else np.asarray(env_step_budget)
    n_done = 0
    for it in range(config.iterations):
        if budget is not None and (env_steps[:it].sum(axis=0) >= budget).all():
            break
        n_done = it + 1
        optimizer.zero_grad()
        out = autograd.episode(sim, policy, n_ctrl, obs_dim=None if config.open_loop else dims.obs_dim,
                               truncate=config.truncate, task=task or DEFAULT_TASK)
        (-out["fitness"].sum()).backward()
        fit = out["fitness"].detach().numpy()
        better = fit > best_fitness
        if budget is not None:              # the best within the budget
            better &= env_steps[:it].sum(axis=0) + out["env_steps"] <= budget
        best_fitness[better], best_params[better] = fit[better], params.detach().numpy()[better]
        norms = clip_per_body(params.grad, config.clip_norm)
        optimizer.step()
        fitness[it], env_steps[it], grad_norm[it] = fit, out["env_steps"], norms.numpy()
        if callback is not None:
            callback(dict(iteration=it, fitness=fit, env_steps=out["env_steps"], grad_norm=norms.numpy(),
                          seconds=time.perf_counter() - start))
    return GradResult(morphology_ids=ids, fitness=fitness[:n_done], env_steps=env_steps[:n_done],
                      grad_norm=grad_norm[:n_done], best_fitness=best_fitness, best_params=best_params,
                      seconds=time.perf_counter() - start)
