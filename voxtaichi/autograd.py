"""PyTorch bridge to the differentiable simulator: a task's episodes whose fitness backpropagates.

`ControlStep` is a `torch.autograd.Function` for one control step of a `DiffSimulator`:
(state, action) -> (positions after each env step, end state). Its forward runs the fast
forward driver; its backward re-runs that control step with the differentiable driver under
`ti.ad.Tape`, so an episode keeps only the states at control-step boundaries (checkpointing)
and torch's autograd composes the physics with whatever produced the actions (e.g. an MLP of
the observation, itself a differentiable function of the state). `episode` chains control steps
into a task's closed loop (Walker-v0 by default); reward, termination and fitness are the
task's (`voxtaichi.tasks`), the very code `voxtaichi.rollout.run_episodes` runs on NumPy arrays,
here on torch tensors.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from torch.autograd.function import once_differentiable

from voxtaichi.physics.diff import DiffSimulator
from voxtaichi.tasks import Episodes, Task
from voxtaichi.tasks.base import protocol
from voxtaichi.tasks.suite import get_task
from voxtaichi.tasks.walker import WALKER


class ControlStep(torch.autograd.Function):
    """One segment of `sim`: (x, v, vt, action) -> (x_env, v_end, vt_end, completed).

    Shapes as `DiffSimulator.forward_fast`; `running` (bool [N], not differentiated) says which
    robots move. Gradients of robots whose state became non-finite are set to zero (there is no
    meaningful linearisation of a diverged trajectory).
    """

    @staticmethod
    def forward(ctx, sim: DiffSimulator, running: np.ndarray, x, v, vt, action):
        x_env, v_end, vt_end, completed = sim.forward_fast(*(_np(a) for a in (x, v, vt, action)),
                                                           running)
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


Policy = Callable[[int, torch.Tensor], torch.Tensor]


def episode(sim: DiffSimulator, policy: Policy, n_control_steps: int, obs_dim: int | None = None,
            control_penalty: float | None = None, truncate: int = 0,
            task: Task = WALKER) -> dict:
    """One differentiable episode of `task` per loaded robot (the paper's closed loop).

    Args:
        sim: a loaded DiffSimulator; its `env_steps` is the action repeat. It is put on the
            task's terrain.
        policy: `policy(k, obs)` maps control step k and observations float [N, obs_dim] to
            actions [N, A] (actuator order; values outside [0.6, 1.6] are clipped, with zero
            gradient there, as EvoGym clips them).
        n_control_steps: episode length in control steps (the horizon is n_control_steps *
            sim.env_steps env steps).
        obs_dim: zero-pad observations to this width.
        control_penalty: subtracted from the fitness after every control step executed
            (default: the task's, 0.05).
        truncate: if > 0, backpropagate through windows of this many control steps only
            (truncated backpropagation through time: the state entering a window is detached).
        task: the task (`voxtaichi.tasks.Task`), default Walker-v0.

    Returns:
        dict with fitness (tensor [N], differentiable; equals `run_episodes`' fitness) and
        env_steps (int array [N]).
    """
    task = get_task(task)
    control_penalty = protocol(task)[1] if control_penalty is None else control_penalty
    sim.set_terrain(task.terrain)
    x, v, vt = (torch.from_numpy(a) for a in sim.initial_state())
    vel = v                                       # what EvoGym reports (stored state)
    episodes = Episodes(task, x, sim.bodies.robot_points)
    for k in range(n_control_steps):
        if not episodes.live.any():
            break
        if truncate and k and k % truncate == 0:
            x, v, vt, vel = (a.detach() for a in (x, v, vt, vel))
            episodes.detach()
        obs = episodes.observation(vel, obs_dim)
        action = policy(k, obs)
        x_env, v_end, vt_end, completed = ControlStep.apply(sim, episodes.live.copy(), x, v, vt,
                                                            action)
        in_control = episodes.live.copy()
        for r in range(sim.env_steps):
            episodes.step(x_env[:, r], completed[:, r].numpy())
        episodes.end_control_step(in_control, control_penalty)
        vel = torch.where(torch.from_numpy(episodes.live.copy())[:, None, None], v_end, vel)
        x, v, vt = x_env[:, -1], v_end, vt_end
    return dict(fitness=episodes.fitness, env_steps=episodes.env_steps)
