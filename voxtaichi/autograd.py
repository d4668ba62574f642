"""PyTorch bridge to the differentiable simulator: Walker-v0 episodes whose fitness backpropagates.

`ControlStep` is a `torch.autograd.Function` for one control step of a `DiffSimulator`:
(state, action) -> (positions after each env step, end state). Its forward runs the fast
forward driver; its backward re-runs that control step with the differentiable driver under
`ti.ad.Tape`, so an episode keeps only the states at control-step boundaries (checkpointing)
and torch's autograd composes the physics with whatever produced the actions (e.g. an MLP of
the observation, itself a differentiable function of the state). `episode` chains control steps
into Walker-v0's closed loop with the same reward, termination and fitness as
`voxtaichi.rollout.run_episodes`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from torch.autograd.function import once_differentiable

from voxtaichi import runtime
from voxtaichi.bodies import Bodies
from voxtaichi.physics.constants import VOXEL_SIZE
from voxtaichi.physics.diff import DiffSimulator
from voxtaichi.rollout import grid_capacity
from voxtaichi.tasks import walker

_CACHE: dict = {}


def simulator_for(bodies: Bodies, precision: str = "f64", arch: str = "cpu",
                  env_steps: int = walker.ACTION_REPEAT) -> DiffSimulator:
    """A cached DiffSimulator that fits `bodies`, loaded: the grid's full padding and a
    power-of-two capacity, so that batches of one grid share compiled kernels."""
    generation = runtime.ensure(arch, precision)
    grid = tuple(int(x) for x in np.max([cb.body.shape for cb in bodies.compiled], axis=0))
    capacity = 1 << max(0, int(np.ceil(np.log2(bodies.size))))
    key = (capacity, grid, env_steps, precision, arch, generation)
    if key not in _CACHE:
        _CACHE.clear()                     # one at a time: each holds a segment of slots
        _CACHE[key] = DiffSimulator(capacity, *grid_capacity(grid), precision=precision, arch=arch,
                                    env_steps=env_steps, max_actions=grid[0] * grid[1])
    sim = _CACHE[key]
    sim.load(bodies)
    return sim


class ControlStep(torch.autograd.Function):
    """One segment of `sim`: (x, v, vt, action) -> (x_env, v_end, vt_end, completed).

    Shapes as `DiffSimulator.step`; `running` (bool [N], not differentiated) says which robots
    move. Gradients of robots whose state became non-finite are set to zero (there is no
    meaningful linearisation of a diverged trajectory).
    """

    @staticmethod
    def forward(ctx, sim: DiffSimulator, running: np.ndarray, x, v, vt, action):
        x_env, v_end, vt_end, completed = sim.step(*(_np(a) for a in (x, v, vt, action)), running)
        ctx.sim, ctx.bodies, ctx.running = sim, sim.bodies, running
        ctx.save_for_backward(x, v, vt, action)
        completed = torch.from_numpy(completed)
        ctx.mark_non_differentiable(completed)
        return _like(x_env, x), _like(v_end, x), _like(vt_end, x), completed

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_x_env, grad_v_end, grad_vt_end, _grad_completed):
        x, v, vt, action = ctx.saved_tensors
        if ctx.sim.bodies is not ctx.bodies:
            raise RuntimeError("the DiffSimulator was loaded with other bodies between forward and backward")
        grads = ctx.sim.vjp(*(_np(a) for a in (x, v, vt, action, grad_x_env, grad_v_end, grad_vt_end)),
                            running=ctx.running)
        grads = list(grads)
        grads[3] = grads[3][:, :action.shape[1]]
        finite = np.logical_and.reduce([np.isfinite(g).reshape(len(g), -1).all(axis=1) for g in grads])
        return (None, None) + tuple(_like(np.where(finite.reshape((-1,) + (1,) * (g.ndim - 1)), g, 0.0), a)
                                    for g, a in zip(grads, (x, v, vt, action)))


def _np(tensor: torch.Tensor) -> np.ndarray:
    return tensor.detach().cpu().numpy()


def _like(array: np.ndarray, tensor: torch.Tensor) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(array)).to(dtype=tensor.dtype, device=tensor.device)


# ---------------------------------------------------------------------- Walker-v0 in torch
def reported(values: torch.Tensor) -> torch.Tensor:
    """`walker.reported` in torch: what EvoGym's Python API returns."""
    return (values / VOXEL_SIZE) * VOXEL_SIZE


def row_mean(values: torch.Tensor, n_points: np.ndarray) -> torch.Tensor:
    """`walker.row_mean` in torch: mean over axis 1 of [N, P, ...], summed left to right."""
    n = torch.as_tensor(np.asarray(n_points))
    shape = (-1,) + (1,) * (values.ndim - 2)
    total = values[:, 0]
    for i in range(1, values.shape[1]):
        total = torch.where((i < n).reshape(shape), total + values[:, i], total)
    return total / n.reshape(shape).to(values.dtype)


def center_of_mass(positions: torch.Tensor, n_points: np.ndarray) -> torch.Tensor:
    """`walker.center_of_mass` in torch: [N, 2] from internal positions [N, P, 2]."""
    return row_mean(reported(positions), n_points)


def observation(positions: torch.Tensor, velocities: torch.Tensor, n_points: np.ndarray,
                obs_dim: int | None = None) -> torch.Tensor:
    """`walker.observation` in torch: [N, obs_dim] (COM velocity, then point positions relative
    to the COM, all x then all y, zero-padded), differentiable in positions and velocities."""
    n, p = positions.shape[:2]
    width = obs_dim or 2 + 2 * p
    scaled_p = positions / VOXEL_SIZE
    vel_com = row_mean(velocities / VOXEL_SIZE, n_points) * VOXEL_SIZE
    rel = (scaled_p - row_mean(scaled_p, n_points)[:, None, :]) * VOXEL_SIZE
    counts = np.asarray(n_points)[:, None]
    valid = np.arange(p)[None, :] < counts
    spare = width - 2                            # a column past the packed entries, dropped
    cols_x = torch.from_numpy(np.where(valid, np.arange(p)[None, :], spare))
    cols_y = torch.from_numpy(np.where(valid, counts + np.arange(p)[None, :], spare))
    packed = rel.new_zeros((n, width - 1)).scatter(1, cols_x, rel[..., 0]).scatter(1, cols_y, rel[..., 1])
    return torch.cat([vel_com, packed[:, :spare]], dim=1)


Policy = Callable[[int, torch.Tensor], torch.Tensor]


def episode(sim: DiffSimulator, policy: Policy, n_control_steps: int, obs_dim: int | None = None,
            control_penalty: float = walker.CONTROL_PENALTY, truncate: int = 0) -> dict:
    """One differentiable Walker-v0 episode per loaded robot (the paper's closed loop).

    Args:
        sim: a loaded DiffSimulator; its `env_steps` is the action repeat.
        policy: `policy(k, obs)` maps control step k and observations float [N, obs_dim] to
            actions [N, A] (actuator order; values outside [0.6, 1.6] are clipped, with zero
            gradient there, as EvoGym clips them).
        n_control_steps: episode length in control steps (the horizon is n_control_steps *
            sim.env_steps env steps).
        obs_dim: zero-pad observations to this width.
        control_penalty: subtracted from the fitness after every control step executed.
        truncate: if > 0, backpropagate through windows of this many control steps only
            (truncated backpropagation through time: the state entering a window is detached).

    Returns:
        dict with fitness (tensor [N], differentiable; equals `run_episodes`' fitness) and
        env_steps (int array [N]).
    """
    n, n_points = sim.n_loaded, sim.bodies.n_points
    x, v, vt = (torch.from_numpy(a) for a in sim.initial_state())
    pos, vel = x, v                               # what EvoGym reports (stored state)
    com = center_of_mass(pos, n_points)[:, 0]
    fitness = torch.zeros(n, dtype=torch.float64)
    live = np.ones(n, dtype=bool)
    env_steps = np.zeros(n, dtype=np.int64)
    for k in range(n_control_steps):
        if not live.any():
            break
        if truncate and k and k % truncate == 0:
            x, v, vt, pos, vel, com = (a.detach() for a in (x, v, vt, pos, vel, com))
        action = policy(k, observation(pos, vel, n_points, obs_dim))
        x_env, v_end, vt_end, completed = ControlStep.apply(sim, live.copy(), x, v, vt, action)
        in_control = torch.from_numpy(live.copy())
        for r in range(sim.env_steps):
            alive = torch.from_numpy(live.copy())
            done = completed[:, r]
            new_pos = torch.where(done[:, None, None], x_env[:, r], pos)
            com_after = center_of_mass(new_pos, n_points)[:, 0]
            unstable = alive & ~done
            reached = com_after > walker.GOAL_X
            reward = com_after - com
            reward = torch.where(unstable, reward - walker.UNSTABLE_PENALTY, reward)
            reward = torch.where(reached, reward + 1.0, reward)
            fitness = torch.where(alive, fitness + reward, fitness)
            env_steps += live
            pos = torch.where(alive[:, None, None], new_pos, pos)
            com = torch.where(alive, com_after, com)
            live &= ~(unstable | reached).numpy()
        fitness = torch.where(in_control, fitness - control_penalty, fitness)
        vel = torch.where(torch.from_numpy(live.copy())[:, None, None], v_end, vel)
        x, v, vt = x_env[:, -1], v_end, vt_end
    return dict(fitness=fitness, env_steps=env_steps)
