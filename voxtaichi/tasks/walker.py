"""EvoGym's Walker-v0 task: observation, reward and termination, read from simulator state.

Written once for every driver: each function runs on NumPy arrays (`voxtaichi.rollout`,
`voxtaichi.gym`) and on torch tensors (`voxtaichi.autograd`, where the reward and the
observation are differentiable functions of the simulated state); the array namespace is
taken from the arrays given (`namespace`). Bookkeeping that is never differentiated (point
counts, which robots are still running, env-step counts) is NumPy in both.

All functions are vectorised over a batch of robots with padded points; `n_points` [N] says how
many entries of each row are real. Values follow EvoGym's Python API exactly: positions are
reported as (x / 0.1) * 0.1 and means are plain left-to-right sums divided by n.
"""

from __future__ import annotations

import numpy as np

from voxtaichi.bodies import grid_capacity
from voxtaichi.physics.constants import VOXEL_SIZE

GOAL_X = 99 * VOXEL_SIZE        # episode ends with a bonus once the COM passes it
GOAL_BONUS = 1.0
UNSTABLE_PENALTY = 3.0
MAX_ENV_STEPS = 500             # Walker-v0's time limit
CONTROL_PENALTY = 0.05          # the paper's penalty per control step (not part of Walker-v0)
ACTION_REPEAT = 5               # the paper's env steps per control step


# ---------------------------------------------------------------------- array namespaces
class _NumpyOps:
    """The few array operations the task needs, for NumPy arrays."""

    @staticmethod
    def asarray(values, like):
        """NumPy bookkeeping (bool or int arrays) as an array of `like`'s kind."""
        return np.asarray(values)

    @staticmethod
    def counts(n_points, like):
        """Point counts as divisors: NumPy keeps the integers (and promotes as NumPy does)."""
        return np.asarray(n_points)

    @staticmethod
    def to_numpy(values) -> np.ndarray:
        return np.asarray(values)

    @staticmethod
    def zeros(shape, like, dtype=None):
        return np.zeros(shape, dtype=like.dtype if dtype is None else dtype)

    where = staticmethod(np.where)
    concat = staticmethod(lambda arrays, axis: np.concatenate(arrays, axis=axis))
    take_along = staticmethod(lambda values, index, axis: np.take_along_axis(values, index, axis))


class _TorchOps:
    """The same operations for torch tensors (on the tensors' device, differentiable)."""

    def __init__(self):
        import torch
        self.torch = torch

    def asarray(self, values, like):
        return self.torch.as_tensor(np.asarray(values), device=like.device)

    def counts(self, n_points, like):
        return self.asarray(n_points, like).to(like.dtype)

    @staticmethod
    def to_numpy(values) -> np.ndarray:
        return values.detach().cpu().numpy()

    def zeros(self, shape, like, dtype=None):
        dtype = like.dtype if dtype is None else getattr(self.torch, np.dtype(dtype).name)
        return self.torch.zeros(shape, dtype=dtype, device=like.device)

    def where(self, cond, a, b):
        return self.torch.where(cond, a, b)

    def concat(self, arrays, axis):
        return self.torch.cat(arrays, dim=axis)

    def take_along(self, values, index, axis):
        return self.torch.take_along_dim(values, index, dim=axis)


_NUMPY = _NumpyOps()
_TORCH = None


def namespace(values):
    """The operations for arrays like `values`: NumPy arrays or torch tensors."""
    global _TORCH
    if isinstance(values, np.ndarray):
        return _NUMPY
    if type(values).__module__.startswith("torch"):
        if _TORCH is None:
            _TORCH = _TorchOps()
        return _TORCH
    raise TypeError(f"expected a NumPy array or a torch tensor, got {type(values).__name__}")


# ---------------------------------------------------------------------- observation
def observation_dim(n_points: int) -> int:
    """Width of a Walker-v0 observation of a robot with `n_points` points: COM velocity (2)
    and every point's position relative to the COM (2 each)."""
    return 2 + 2 * int(n_points)


def grid_observation_dim(grid) -> int:
    """The observation width padded to a full (rows, cols) grid: 34 for 3x3 (the paper's MLP
    input)."""
    return observation_dim(grid_capacity(grid)[0])


def reported(values):
    """What EvoGym's Python API returns for internal positions or velocities."""
    return (values / VOXEL_SIZE) * VOXEL_SIZE


def row_mean(values, n_points: np.ndarray):
    """Mean over the point axis (axis 1) of [N, P, ...], summed left to right as EvoGym does."""
    ops = namespace(values)
    n_points = np.asarray(n_points)
    shape = (-1,) + (1,) * (values.ndim - 2)
    total = values[:, 0]
    for i in range(1, values.shape[1]):
        total = ops.where(ops.asarray(i < n_points, values).reshape(shape), total + values[:, i],
                          total)
    return total / ops.counts(n_points, values).reshape(shape)


def center_of_mass(positions, n_points: np.ndarray):
    """Robot centre of mass [N, 2] from internal positions [N, P, 2], as Walker-v0 computes it."""
    return row_mean(reported(positions), n_points)


def observation(positions, velocities, n_points: np.ndarray, obs_dim: int | None = None):
    """Walker-v0 observation [N, obs_dim] (default 2 + 2P), zero-padded (e.g. to 34 for 3x3).

    Layout: COM velocity (x, y), then point positions relative to the COM, all x then all y.
    Differentiable in positions and velocities for torch tensors.

    Args:
        positions, velocities: float [N, P, 2] internal (stored) state.
        n_points: int [N] real points per row.
    """
    ops = namespace(positions)
    n, p = positions.shape[:2]
    width = obs_dim or observation_dim(p)
    scaled_p = positions / VOXEL_SIZE
    vel_com = row_mean(velocities / VOXEL_SIZE, n_points) * VOXEL_SIZE
    rel = (scaled_p - row_mean(scaled_p, n_points)[:, None, :]) * VOXEL_SIZE
    # ragged packing: x of every real point, then y, then zeros (column 2P of `source`)
    counts = np.asarray(n_points)[:, None]
    col = np.arange(width - 2)[None, :]
    index = np.where(col < counts, col, np.where(col < 2 * counts, p + col - counts, 2 * p))
    source = ops.concat([rel[..., 0], rel[..., 1], ops.zeros((n, 1), rel)], axis=1)
    packed = ops.take_along(source, ops.asarray(index, source), axis=1)
    obs = ops.concat([vel_com, packed], axis=1)
    return obs.astype(np.float64) if ops is _NUMPY else obs   # NumPy: float64, as EvoGym's


# ---------------------------------------------------------------------- reward and termination
def step_rewards(com_before, com_after, unstable: np.ndarray):
    """Walker-v0 reward and termination of one env step.

    Args:
        com_before, com_after: float [N] COM x before and after the step.
        unstable: bool [N], EvoGym reported the step unstable (state unchanged).

    Returns:
        (reward float [N], terminated bool [N], reached_goal bool [N]); the flags are NumPy.
    """
    ops = namespace(com_after)
    reward = com_after - com_before
    reward = ops.where(ops.asarray(unstable, reward), reward - UNSTABLE_PENALTY, reward)
    reached = com_after > GOAL_X
    reward = ops.where(reached, reward + GOAL_BONUS, reward)
    reached = ops.to_numpy(reached)
    return reward, np.asarray(unstable) | reached, reached


def env_step(com, positions_after, completed: np.ndarray, n_points: np.ndarray):
    """Walker-v0's outcome of one env step of every robot (no notion of episodes ending).

    Args:
        com: float [N, 2] centre of mass before the step.
        positions_after: float [N, P, 2] internal positions reported after the step (those
            before it where the step did not complete).
        completed: bool [N] the step ran to its end; False: EvoGym's instability test stopped
            it, which is penalised and ends the episode.
        n_points: int [N] real points per robot.

    Returns:
        (com_after float [N, 2], reward float [N], terminated bool [N], reached_goal bool [N]).
    """
    com_after = center_of_mass(positions_after, n_points)
    reward, terminated, reached = step_rewards(com[:, 0], com_after[:, 0],
                                               ~np.asarray(completed, dtype=bool))
    return com_after, reward, terminated, reached


class Episodes:
    """Walker-v0 episodes of a batch of robots, advanced one env step at a time.

    The one place where an env step's outcome is tallied: positions reported after the step
    (unchanged where EvoGym found it unstable), centre of mass, reward, goal bonus, instability
    penalty, termination, fitness and the per-control-step penalty. Robots that terminated are
    frozen. Works on NumPy arrays and on torch tensors alike (fitness then backpropagates).

    Args:
        positions: float [N, P, 2] internal positions at the start.
        n_points: int [N] real points per robot.

    Attributes:
        positions: float [N, P, 2] internal positions as last reported.
        com: float [N, 2] centre of mass as last reported.
        fitness: float64 [N] rewards so far minus the control penalties.
        live: bool [N] (NumPy) robots whose episode has not terminated.
        env_steps: int64 [N] (NumPy) env steps each robot has taken.
    """

    def __init__(self, positions, n_points: np.ndarray):
        self.ops = namespace(positions)
        self.n_points = np.asarray(n_points)
        self.positions = positions
        self.com = center_of_mass(positions, self.n_points)
        self.fitness = self.ops.zeros(len(self.n_points), positions, np.float64)
        self.live = np.ones(len(self.n_points), dtype=bool)
        self.env_steps = np.zeros(len(self.n_points), dtype=np.int64)

    def step(self, new_positions, completed: np.ndarray):
        """Tally one env step of every live robot.

        Args:
            new_positions: float [N, P, 2] internal positions after the step (ignored where
                the step did not complete).
            completed: bool [N] the step ran to its end (EvoGym's instability test did not
                stop it).

        Returns:
            (reward float [N], live_before bool [N], terminated bool [N]): the step's reward
            (meaningful where live_before) and which robots it ended.
        """
        ops, alive = self.ops, self.live.copy()
        completed = np.asarray(completed, dtype=bool)
        positions = ops.where(ops.asarray(completed, new_positions)[:, None, None],
                              new_positions, self.positions)
        com_after, reward, terminated, _ = env_step(self.com, positions, completed, self.n_points)
        live = ops.asarray(alive, reward)
        self.fitness = ops.where(live, self.fitness + reward, self.fitness)
        self.positions = ops.where(live[:, None, None], positions, self.positions)
        self.com = ops.where(live[:, None], com_after, self.com)
        self.env_steps += alive
        ended = alive & terminated
        self.live = alive & ~terminated
        return reward, alive, ended

    def detach(self):
        """Cut the torch graph at the current positions and centre of mass (truncated
        backpropagation through time; the fitness so far keeps its graph)."""
        self.positions, self.com = self.positions.detach(), self.com.detach()

    def end_control_step(self, in_control: np.ndarray, penalty: float = CONTROL_PENALTY):
        """Subtract `penalty` from every robot that was live when the control step began."""
        live = self.ops.asarray(in_control, self.fitness)
        self.fitness = self.ops.where(live, self.fitness - penalty, self.fitness)


# ---------------------------------------------------------------------- summaries
def _com_x_at(positions: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """COM x [N] after env step `steps[i]` of reported positions [N, T+1, P, 2] (NaN: absent)."""
    n_points = np.sum(~np.isnan(positions[:, 0, :, 0]), axis=1)
    at = np.nan_to_num(positions[np.arange(len(positions)), np.asarray(steps)])
    return center_of_mass(at, n_points)[:, 0]


def walked_distance(positions: np.ndarray, env_steps: np.ndarray) -> np.ndarray:
    """Centre-of-mass x displacement [N] from the start to each robot's last env step.

    Args:
        positions: float [N, T+1, P, 2] reported positions after each env step, NaN for absent
            points (as `voxtaichi.rollout_open_loop` returns them).
        env_steps: int [N] env steps each robot took.
    """
    positions = np.asarray(positions)
    return _com_x_at(positions, env_steps) - _com_x_at(positions, np.zeros(len(positions), int))


def fitness_terms(positions: np.ndarray, env_steps: np.ndarray, done_at: np.ndarray,
                  action_repeat: int = ACTION_REPEAT,
                  control_penalty: float = CONTROL_PENALTY) -> dict:
    """What each episode's fitness is made of: fitness = distance - control_penalty +
    goal_bonus - unstable_penalty (equal up to round-off: rewards are summed step by step).

    Args:
        positions: float [N, T+1, P, 2] reported positions (NaN for absent points).
        env_steps: int [N] env steps taken; done_at: int [N] env step of termination or -1.

    Returns:
        dict of [N] arrays: distance (COM x walked, simulation units: 1 = 10 voxels),
        control_steps (int), control_penalty, goal_bonus (GOAL_BONUS where the COM passed
        GOAL_X), unstable_penalty (UNSTABLE_PENALTY where EvoGym's instability test ended it).
    """
    positions, env_steps = np.asarray(positions), np.asarray(env_steps)
    ended = np.asarray(done_at) >= 0
    reached = ended & (_com_x_at(positions, env_steps) > GOAL_X)
    control_steps = -(-env_steps // action_repeat)
    return dict(distance=walked_distance(positions, env_steps), control_steps=control_steps,
                control_penalty=control_penalty * control_steps,
                goal_bonus=np.where(reached, GOAL_BONUS, 0.0),
                unstable_penalty=np.where(ended & ~reached, UNSTABLE_PENALTY, 0.0))
