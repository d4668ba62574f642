"""Batched episodes of a task (Walker-v0 by default): open-loop action schedules and the
paper's MLP controller.

These are the simulator's public contract (`voxtaichi.rollout_open_loop`,
`voxtaichi.evaluate_mlp`). Every robot's result depends only on its own body and inputs. The
task (`voxtaichi.tasks.Task`) brings its world (the terrain the simulator loads) and its
observation, reward and termination; the simulator never sees it.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from voxtaichi.bodies import Bodies
from voxtaichi.mlp import MLPBatch, mlp_dims
from voxtaichi.physics.cache import STEPS_PER_CALL, SimulatorCache, thread_cache
from voxtaichi.physics.constants import ACTION_LOW
from voxtaichi.scene import compile_for_task
from voxtaichi.tasks import Episodes, Task
from voxtaichi.tasks.base import protocol
from voxtaichi.tasks.arrays import reported
from voxtaichi.tasks.suite import get_task
from voxtaichi.tasks.walker import WALKER

# Version of `evaluate_mlp`'s arithmetic, recorded in every manifest: the same inputs give the
# same fitness, to the bit, exactly when the versions agree. 1: NumPy's einsum and exp (their
# last bit depends on the CPU's vector extensions); 2: the portable forward pass
# (`voxtaichi.portable`), the same bits on every CPU.
EVALUATOR_VERSION = 2


def run_episodes(bodies: Bodies, policy: Callable[[int, np.ndarray], np.ndarray],
                 n_control_steps: int, action_repeat: int | None = None,
                 max_env_steps: int | None = None,
                 control_penalty: float | None = None, obs_dim: int | None = None,
                 record_positions: bool = False, observe: bool = True, precision: str = "f64",
                 arch: str = "cpu", cache: SimulatorCache | None = None,
                 task: Task = WALKER) -> dict:
    """Run one episode of `task` per robot; `policy(k, obs)` gives control step k's actions.

    Args:
        bodies: compiled batch of N robots.
        policy: maps (control step index, observation float [N, obs_dim]) to actions
            float [N, A] in row-major actuator order; it is called once per control step, in
            order (without observations, several control steps run in one kernel call).
        n_control_steps: most control steps; each holds its action for `action_repeat` env steps
            (default: the task's, 5 on every task).
        max_env_steps: time limit in env steps (default: the task's horizon).
        control_penalty: subtracted from the fitness after every control step executed
            (default: the task's, the paper's 0.05).
        obs_dim: zero-pad observations to this width.
        record_positions: also return reported positions after every env step.
        observe: compute observations for the policy (open-loop policies pass False and
            receive None).
        cache: where the simulator comes from (default: the calling thread's own cache).
        task: the task (default Walker-v0): its terrain, observation, reward and termination.

    Returns:
        dict with rewards [N, T] (NaN after termination), done_at int [N] (env step of
        termination, -1 if none), env_steps int [N], fitness [N], com [N, K+1, 2] (COM after
        each control step, NaN after termination), and with record_positions positions
        [N, T+1, P, 2] (NaN for absent points and after termination).
    """
    task = get_task(task)
    repeat, penalty = protocol(task)
    action_repeat = repeat if action_repeat is None else action_repeat
    max_env_steps = task.horizon if max_env_steps is None else max_env_steps
    control_penalty = penalty if control_penalty is None else control_penalty
    n_env = min(max_env_steps, n_control_steps * action_repeat)
    cache = thread_cache() if cache is None else cache
    sim = cache.simulator(bodies, precision, arch, max(STEPS_PER_CALL, action_repeat),
                          task.terrain)
    # closed loop: one control step per kernel call; open loop: as many as fit in one call
    per_call = 1 if observe else max(1, sim.max_steps_per_call // action_repeat)
    pos, vel = sim.stored()
    episodes = Episodes(task, pos, bodies.robot_points)
    log = _EpisodeLog(bodies.n_points, n_env, n_control_steps, episodes.com,
                      reported(pos) if record_positions else None)
    t = 0
    for k0 in range(0, n_control_steps, per_call):
        controls = range(k0, min(k0 + per_call, n_control_steps))
        steps = min(action_repeat * len(controls), n_env - t)
        if steps <= 0 or not episodes.live.any():
            break
        obs = episodes.observation(vel, obs_dim, positions=pos) if observe else None
        sim.set_actions(np.stack([policy(k, obs) for k in controls], axis=1))
        history = sim.step(steps, action_repeat)
        completed = sim.status_and_time()[1][:, None] > t + np.arange(steps)[None, :]
        live_at_call = episodes.live.copy()
        _tally(episodes, log, history, completed, t, k0, action_repeat, control_penalty)
        t += steps
        if (live_at_call & ~episodes.live).any():
            sim.stop(~episodes.live)
        if observe:
            pos, vel = sim.stored()
    return log.result(episodes)



class _EpisodeLog:
    """What `run_episodes` returns besides the tally: rewards and terminations per env step, the
    centre of mass per control step and, if asked, the reported positions per env step."""

    def __init__(self, n_points: np.ndarray, n_env: int, n_control_steps: int, com, positions):
        n = len(n_points)
        self.n_points = n_points
        self.rewards = np.full((n, n_env), np.nan)
        self.done_at = np.full(n, -1, dtype=np.int64)
        self.com = np.full((n, n_control_steps + 1, 2), np.nan)
        self.com[:, 0] = com
        self.positions = None
        if positions is not None:
            self.positions = np.full((n, n_env + 1, positions.shape[1], 2), np.nan)
            self.positions[:, 0] = positions

    def result(self, episodes: Episodes) -> dict:
        out = dict(rewards=self.rewards, done_at=self.done_at, env_steps=episodes.env_steps,
                   fitness=episodes.fitness, com=self.com)
        if self.positions is not None:
            absent = np.arange(self.positions.shape[2])[None, :] >= self.n_points[:, None]
            self.positions[np.broadcast_to(absent[:, None, :], self.positions.shape[:3])] = np.nan
            out["positions"] = self.positions
        return out


def _tally(episodes: Episodes, log: _EpisodeLog, history: np.ndarray, completed: np.ndarray,
           t: int, k0: int, action_repeat: int, control_penalty: float) -> None:
    """Tallies one kernel call's env steps (history [N, steps, P, 2] from env step t, control
    step k0 on): each step's reward and termination, and at the end of every control step its
    penalty and the centre of mass."""
    for r in range(history.shape[1]):
        if r % action_repeat == 0:
            in_control = episodes.live.copy()
        reward, stepped, ended = episodes.step(history[:, r], completed[:, r])
        log.rewards[stepped, t + r] = reward[stepped]
        if log.positions is not None:
            log.positions[stepped, t + r + 1] = reported(history[stepped, r])
        log.done_at[ended] = t + r + 1
        if r % action_repeat == action_repeat - 1 or r == history.shape[1] - 1:
            episodes.end_control_step(in_control, control_penalty)
            log.com[in_control, k0 + r // action_repeat + 1] = episodes.com[in_control]


def _bodies_array(bodies, mixed_ok: bool = True):
    """Bodies as one int array [N, R, C], or, for a sequence of bodies of different sizes, the
    list of them (each simulated as its own grid, so its result is what it would be alone).

    Raises:
        ValueError: bad shapes, or sizes mixed where `mixed_ok` is False.
    """
    if not isinstance(bodies, np.ndarray) and len(bodies) and \
            len({np.shape(b) for b in bodies}) > 1 and all(np.ndim(b) == 2 for b in bodies):
        if not mixed_ok:
            raise ValueError("the paper's controller is laid out for one grid: give bodies of one "
                             f"size per batch, got {sorted({np.shape(b) for b in bodies})}")
        return [np.asarray(b) for b in bodies]
    arr = np.asarray(bodies)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3:
        raise ValueError(f"bodies must be an int array [N, R, C] or a sequence of [R, C] "
                         f"bodies, got shape {arr.shape}")
    return arr


def rollout_open_loop(bodies, actions, action_repeat: int | None = None,
                      max_env_steps: int | None = None, precision: str = "f64",
                      arch: str = "cpu", cache: SimulatorCache | None = None,
                      task: Task = WALKER) -> dict:
    """Open-loop episodes of `task` (default Walker-v0).

    Args:
        bodies: int [N, R, C] material grids (R, C <= 10), or a sequence of bodies of different
            sizes (one batch, one simulator where the capacity allows).
        actions: float [N, n_ctrl, K], each robot's row-major voxel order of its own grid in
            its first R*C entries (K: the most cells of a body); entries of non-actuator voxels
            are ignored. Each row is held for `action_repeat` env steps (default: the
            task's, 5).
        max_env_steps: time limit in env steps (default: the task's horizon, Walker-v0's 500).
        cache: where the simulator comes from (default: the calling thread's own cache).
        task: the task (`voxtaichi.tasks.Task`) or its name, default Walker-v0.

    Returns:
        dict: positions [N, T+1, P, 2] (P = points of the full grid, 16 for 3x3; EvoGym point
        order, NaN for absent points and after termination), rewards [N, T] (the task's,
        without the per-control-step penalty; NaN after termination), done_at int [N] (-1 if
        none), fitness [N] (rewards minus the task's control penalty, 0.05, per control step
        executed), env_steps int [N].
    """
    arr = _bodies_array(bodies)
    task = get_task(task)
    max_env_steps = task.horizon if max_env_steps is None else max_env_steps
    actions = np.asarray(actions, dtype=np.float64)
    n_cells = max(np.size(b) for b in arr)
    if actions.ndim != 3 or actions.shape[0] != len(arr) or actions.shape[2] != n_cells:
        raise ValueError(f"actions must have shape [N={len(arr)}, n_ctrl, {n_cells}], "
                         f"got {actions.shape}")
    batch = compile_for_task(arr, task)
    cells = np.where(batch.actuator_cells >= 0, batch.actuator_cells, 0)

    def policy(k, _obs):
        return np.take_along_axis(actions[:, k], cells, axis=1)

    out = run_episodes(batch, policy, actions.shape[1], action_repeat, max_env_steps,
                       record_positions=True, observe=False, precision=precision, arch=arch,
                       cache=cache, task=task)
    return {key: out[key] for key in ("positions", "rewards", "done_at", "fitness", "env_steps")}


def evaluate_mlp(bodies, weights, precision: str = "f64", arch: str = "cpu",
                 max_env_steps: int | None = None,
                 action_repeat: int | None = None, return_first_steps: int = 0,
                 record_positions: bool = False, cache: SimulatorCache | None = None,
                 task: Task = WALKER) -> dict:
    """The paper's closed loop: MLP controllers on `task` (default Walker-v0), one per robot.

    Args:
        bodies: int [N, R, C] material grids, all of one grid size (the controller's layout is
            the grid's).
        weights: float64 [N, W] flat MLP parameters in nn.Linear order (W = 1417 for 3x3 on
            Walker-v0; `voxtaichi.mlp.mlp_dims(grid, task=...)` for others).
        max_env_steps: time limit in env steps (default: the task's horizon, Walker-v0's 500).
        return_first_steps: also return the padded observations and actions of this many
            first control steps (`first_obs` [N, k, obs_dim], `first_actions` [N, k, n_cells]).
        record_positions: also return `positions` [N, T+1, P, 2] and `rewards` [N, T], as
            `rollout_open_loop` does (for rendering and analysis).
        cache: where the simulator comes from (default: the calling thread's own cache).
        task: the task (`voxtaichi.tasks.Task`) or its name, default Walker-v0; the MLP's input
            is its observation of a full grid (34 wide for 3x3 on Walker-v0).

    Returns:
        dict: fitness [N], env_steps int [N], com [N, n_ctrl + 1, 2] (COM at the start and after
        each of the n_ctrl = max_env_steps / action_repeat control steps, 101 for Walker-v0's
        defaults; NaN after termination).

    Raises:
        ValueError: weights of the wrong shape for the grid and task.
    """
    arr = _bodies_array(bodies, mixed_ok=False)
    grid = arr.shape[1:]
    task = get_task(task)
    max_env_steps = task.horizon if max_env_steps is None else max_env_steps
    dims = mlp_dims(grid, task=task)
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (arr.shape[0], dims.n_params):
        raise ValueError(f"weights must have shape [N={arr.shape[0]}, {dims.n_params}] for {grid[0]}x"
                         f"{grid[1]} bodies on {task.name}, got {weights.shape}")
    batch = compile_for_task(arr, task)
    cells = np.where(batch.actuator_cells >= 0, batch.actuator_cells, 0)
    first_obs, first_actions = [], []
    controller = MLPBatch(weights, grid, task=task)

    def policy(k, obs):
        out = ACTION_LOW + controller(obs)
        if k < return_first_steps:
            first_obs.append(obs)
            first_actions.append(np.where(batch.actuator_cells >= 0,
                                          np.take_along_axis(out, cells, axis=1), 0.0))
        return np.take_along_axis(out, cells, axis=1)

    action_repeat = protocol(task)[0] if action_repeat is None else action_repeat
    n_ctrl = -(-max_env_steps // action_repeat)
    out = run_episodes(batch, policy, n_ctrl, action_repeat, max_env_steps, obs_dim=dims.obs_dim,
                       record_positions=record_positions, precision=precision, arch=arch,
                       cache=cache, task=task)
    result = dict(fitness=out["fitness"], env_steps=out["env_steps"], com=out["com"])
    if record_positions:
        result.update(positions=out["positions"], rewards=out["rewards"], done_at=out["done_at"])
    if return_first_steps:
        result["first_obs"] = np.stack(first_obs, axis=1)
        result["first_actions"] = np.stack(first_actions, axis=1)
    return result
