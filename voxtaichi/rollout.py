"""Batched Walker-v0 episodes: open-loop action schedules and the paper's MLP controller.

These are the simulator's public contract (`voxtaichi.rollout_open_loop`,
`voxtaichi.evaluate_mlp`). Every robot's result depends only on its own body and inputs.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Callable

import numpy as np

from voxtaichi import runtime
from voxtaichi.bodies import Bodies, compile_bodies
from voxtaichi.mlp import mlp_dims, mlp_forward
from voxtaichi.physics.simulator import RUNNING, UNSTABLE, Simulator
from voxtaichi.tasks import walker

_CACHE: "OrderedDict[tuple, Simulator]" = OrderedDict()
_CACHE_SIZE = 4
MIN_CAPACITY = 8            # smallest cached batch (capacities are powers of two)
STEPS_PER_CALL = 50         # env steps one kernel call may run (open-loop: 10 control steps)


def grid_capacity(grid: tuple[int, int]) -> tuple[int, int, int]:
    """(points, springs, voxels) of a completely filled grid: the padding every batch of that
    grid shares, so that one compiled simulator serves all of them."""
    rows, cols = grid
    return ((rows + 1) * (cols + 1), rows * (cols + 1) + (rows + 1) * cols + 2 * rows * cols,
            rows * cols)


def simulator_for(bodies: Bodies, precision: str = "f64", arch: str = "cpu",
                  steps_per_call: int = STEPS_PER_CALL) -> Simulator:
    """A cached simulator that fits `bodies` (capacity rounded up to a power of two), loaded.

    All batches of one grid share the grid's full padding, hence one compiled kernel; caching
    the instance also saves re-allocating its arrays in training loops.
    """
    generation = runtime.ensure(arch, precision)
    grid = tuple(int(x) for x in np.max([cb.body.shape for cb in bodies.compiled], axis=0))
    dims = grid_capacity(grid)
    capacity = max(MIN_CAPACITY, 1 << max(0, int(np.ceil(np.log2(bodies.size)))))
    key = (capacity, dims, steps_per_call, precision, arch, generation)
    sim = _CACHE.pop(key, None)
    if sim is None:
        sim = Simulator(capacity, *dims, precision=precision, arch=arch,
                        max_steps_per_call=steps_per_call, max_actions=dims[2])
    _CACHE[key] = sim
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    sim.load(bodies)
    return sim


def run_episodes(bodies: Bodies, policy: Callable[[int, np.ndarray], np.ndarray],
                 n_control_steps: int, action_repeat: int = walker.ACTION_REPEAT,
                 max_env_steps: int = walker.MAX_ENV_STEPS,
                 control_penalty: float = walker.CONTROL_PENALTY, obs_dim: int | None = None,
                 record_positions: bool = False, observe: bool = True, precision: str = "f64",
                 arch: str = "cpu") -> dict:
    """Run one Walker-v0 episode per robot; `policy(k, obs)` gives control step k's actions.

    Args:
        bodies: compiled batch of N robots.
        policy: maps (control step index, observation float [N, obs_dim]) to actions
            float [N, A] in row-major actuator order; it is called once per control step, in
            order (without observations, several control steps run in one kernel call).
        n_control_steps: most control steps; each holds its action for `action_repeat` env steps.
        max_env_steps: time limit in env steps.
        control_penalty: subtracted from the fitness after every control step executed.
        obs_dim: zero-pad observations to this width.
        record_positions: also return reported positions after every env step.
        observe: compute observations for the policy (open-loop policies pass False and
            receive None).

    Returns:
        dict with rewards [N, T] (NaN after termination), done_at int [N] (env step of
        termination, -1 if none), env_steps int [N], fitness [N], com [N, K+1, 2] (COM after
        each control step, NaN after termination), and with record_positions positions
        [N, T+1, P, 2] (NaN for absent points and after termination).
    """
    n = bodies.size
    n_env = min(max_env_steps, n_control_steps * action_repeat)
    sim = simulator_for(bodies, precision, arch, max(STEPS_PER_CALL, action_repeat))
    # closed loop: one control step per kernel call; open loop: as many as fit in one call
    per_call = 1 if observe else max(1, sim.max_steps_per_call // action_repeat)
    n_points = bodies.n_points
    pos, vel = sim.stored()
    com = walker.center_of_mass(pos, n_points)
    rewards = np.full((n, n_env), np.nan)
    fitness = np.zeros(n)
    done_at = np.full(n, -1, dtype=np.int64)
    env_steps = np.zeros(n, dtype=np.int64)
    com_log = np.full((n, n_control_steps + 1, 2), np.nan)
    com_log[:, 0] = com
    n_slots = pos.shape[1]
    positions = None
    if record_positions:
        positions = np.full((n, n_env + 1, n_slots, 2), np.nan)
        positions[:, 0] = walker.reported(pos)
    absent = np.arange(n_slots)[None, :] >= n_points[:, None]
    live = np.ones(n, dtype=bool)
    t = 0
    for k0 in range(0, n_control_steps, per_call):
        controls = range(k0, min(k0 + per_call, n_control_steps))
        steps = min(action_repeat * len(controls), n_env - t)
        if steps <= 0 or not live.any():
            break
        obs = walker.observation(pos, vel, n_points, obs_dim) if observe else None
        sim.set_actions(np.stack([policy(k, obs) for k in controls], axis=1))
        history = sim.step(steps, action_repeat)
        status, time = sim.status_and_time()
        live_at_call = live.copy()
        for r in range(steps):
            if r % action_repeat == 0:
                in_control = live.copy()
            unstable = live & (status == UNSTABLE) & (time == t + r)
            com_after = walker.center_of_mass(history[:, r], n_points)
            reward, terminated, _ = walker.step_rewards(com[:, 0], com_after[:, 0], unstable)
            rewards[live, t + r] = reward[live]
            fitness[live] += reward[live]
            env_steps[live] += 1
            if record_positions:
                positions[live, t + r + 1] = walker.reported(history[live, r])
            com[live] = com_after[live]
            ended = live & terminated
            done_at[ended] = t + r + 1
            live &= ~terminated
            if r % action_repeat == action_repeat - 1 or r == steps - 1:
                k = k0 + r // action_repeat
                fitness[in_control] -= control_penalty
                com_log[in_control, k + 1] = com[in_control]
        t += steps
        if (live_at_call & ~live).any():
            sim.stop(~live)
        if observe:
            pos, vel = sim.stored()
    out = dict(rewards=rewards, done_at=done_at, env_steps=env_steps, fitness=fitness, com=com_log)
    if record_positions:
        positions[np.broadcast_to(absent[:, None, :], positions.shape[:3])] = np.nan
        out["positions"] = positions
    return out


def _bodies_array(bodies) -> np.ndarray:
    arr = np.asarray(bodies)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3:
        raise ValueError(f"bodies must be an int array [N, R, C], got shape {arr.shape}")
    return arr


def rollout_open_loop(bodies, actions, action_repeat: int = 5, max_env_steps: int = 500,
                      precision: str = "f64", arch: str = "cpu") -> dict:
    """Open-loop Walker-v0 episodes.

    Args:
        bodies: int [N, R, C] material grids (R, C <= 3).
        actions: float [N, n_ctrl, R*C], row-major voxel order; entries of non-actuator voxels
            are ignored. Each row is held for `action_repeat` env steps.

    Returns:
        dict: positions [N, T+1, P, 2] (P = points of the full grid, 16 for 3x3; EvoGym point
        order, NaN for absent points and after
        termination), rewards [N, T] (Walker-v0's, without the per-control-step penalty; NaN
        after termination), done_at int [N] (-1 if none), fitness [N] (rewards minus 0.05 per
        control step executed), env_steps int [N].
    """
    arr = _bodies_array(bodies)
    actions = np.asarray(actions, dtype=np.float64)
    n_cells = arr.shape[1] * arr.shape[2]
    if actions.ndim != 3 or actions.shape[0] != arr.shape[0] or actions.shape[2] != n_cells:
        raise ValueError(f"actions must have shape [N={arr.shape[0]}, n_ctrl, {n_cells}], "
                         f"got {actions.shape}")
    batch = compile_bodies(arr)
    cells = np.where(batch.actuator_cells >= 0, batch.actuator_cells, 0)

    def policy(k, _obs):
        return np.take_along_axis(actions[:, k], cells, axis=1)

    out = run_episodes(batch, policy, actions.shape[1], action_repeat, max_env_steps,
                       record_positions=True, observe=False, precision=precision, arch=arch)
    return {key: out[key] for key in ("positions", "rewards", "done_at", "fitness", "env_steps")}


def evaluate_mlp(bodies, weights, precision: str = "f64", arch: str = "cpu",
                 max_env_steps: int = 500, action_repeat: int = 5,
                 return_first_steps: int = 0, record_positions: bool = False) -> dict:
    """The paper's closed loop: MLP controllers on Walker-v0, one per robot.

    Args:
        bodies: int [N, R, C] material grids, all of one grid size.
        weights: float64 [N, W] flat MLP parameters in nn.Linear order (W = 1417 for 3x3).
        return_first_steps: also return the padded observations and actions of this many
            first control steps (`first_obs` [N, k, obs_dim], `first_actions` [N, k, n_cells]).
        record_positions: also return `positions` [N, T+1, P, 2] and `rewards` [N, T], as
            `rollout_open_loop` does (for rendering and analysis).

    Returns:
        dict: fitness [N], env_steps int [N], com [N, 101, 2] (COM after each control step,
        NaN after termination).
    """
    arr = _bodies_array(bodies)
    grid = arr.shape[1:]
    obs_dim, hidden, n_out, n_weights = mlp_dims(grid)
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (arr.shape[0], n_weights):
        raise ValueError(f"weights must have shape [N={arr.shape[0]}, {n_weights}] for {grid[0]}x"
                         f"{grid[1]} bodies, got {weights.shape}")
    batch = compile_bodies(arr)
    cells = np.where(batch.actuator_cells >= 0, batch.actuator_cells, 0)
    first_obs, first_actions = [], []

    def policy(k, obs):
        out = 0.6 + mlp_forward(weights, obs, grid)
        if k < return_first_steps:
            first_obs.append(obs)
            first_actions.append(np.where(batch.actuator_cells >= 0,
                                          np.take_along_axis(out, cells, axis=1), 0.0))
        return np.take_along_axis(out, cells, axis=1)

    n_ctrl = -(-max_env_steps // action_repeat)
    out = run_episodes(batch, policy, n_ctrl, action_repeat, max_env_steps, obs_dim=obs_dim,
                       record_positions=record_positions, precision=precision, arch=arch)
    result = dict(fitness=out["fitness"], env_steps=out["env_steps"], com=out["com"])
    if record_positions:
        result.update(positions=out["positions"], rewards=out["rewards"], done_at=out["done_at"])
    if return_first_steps:
        result["first_obs"] = np.stack(first_obs, axis=1)
        result["first_actions"] = np.stack(first_actions, axis=1)
    return result
