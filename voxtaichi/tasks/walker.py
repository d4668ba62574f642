"""EvoGym's Walker-v0 task: observation, reward and termination, read from simulator state.

All functions are vectorised over a batch of robots with padded points; `n_points` [N] says how
many entries of each row are real. Values follow EvoGym's Python API exactly: positions are
reported as (x / 0.1) * 0.1 and means are plain left-to-right sums divided by n.
"""

from __future__ import annotations

import numpy as np

from voxtaichi.physics.constants import VOXEL_SIZE

GOAL_X = 99 * VOXEL_SIZE        # episode ends with a +1 bonus once the COM passes it
UNSTABLE_PENALTY = 3.0
MAX_ENV_STEPS = 500
CONTROL_PENALTY = 0.05          # the paper's penalty per control step (not part of Walker-v0)
ACTION_REPEAT = 5               # the paper's env steps per control step


def reported(values: np.ndarray) -> np.ndarray:
    """What EvoGym's Python API returns for internal positions or velocities."""
    return (values / VOXEL_SIZE) * VOXEL_SIZE


def row_mean(values: np.ndarray, n_points: np.ndarray) -> np.ndarray:
    """Mean over the point axis (axis 1) of [N, P, ...], summed left to right as EvoGym does."""
    n_points = np.asarray(n_points)
    total = values[:, 0].copy()
    for i in range(1, values.shape[1]):
        take = (i < n_points).reshape((-1,) + (1,) * (values.ndim - 2))
        total = np.where(take, total + values[:, i], total)
    return total / n_points.reshape((-1,) + (1,) * (values.ndim - 2))


def center_of_mass(positions: np.ndarray, n_points: np.ndarray) -> np.ndarray:
    """Robot centre of mass [N, 2] from internal positions [N, P, 2], as Walker-v0 computes it."""
    return row_mean(reported(positions), n_points)


def observation(positions: np.ndarray, velocities: np.ndarray, n_points: np.ndarray,
                obs_dim: int | None = None) -> np.ndarray:
    """Walker-v0 observation [N, 2 + 2P], zero-padded to `obs_dim` (e.g. 34 for 3x3 bodies).

    Layout: COM velocity (x, y), then point positions relative to the COM, all x then all y.
    """
    n, p = positions.shape[:2]
    scaled_p = positions / VOXEL_SIZE
    vel_com = row_mean(velocities / VOXEL_SIZE, n_points) * VOXEL_SIZE
    rel = (scaled_p - row_mean(scaled_p, n_points)[:, None, :]) * VOXEL_SIZE
    valid = np.arange(p)[None, :] < np.asarray(n_points)[:, None]
    width = obs_dim or 2 + 2 * p
    obs = np.zeros((n, width), dtype=np.float64)
    obs[:, :2] = vel_com
    rows = np.broadcast_to(np.arange(n)[:, None], (n, p))[valid]
    x_cols = np.broadcast_to(2 + np.arange(p)[None, :], (n, p))[valid]
    y_cols = (2 + np.asarray(n_points)[:, None] + np.arange(p)[None, :])[valid]
    obs[rows, x_cols] = rel[..., 0][valid]     # ragged packing: x of every point, then y
    obs[rows, y_cols] = rel[..., 1][valid]
    return obs


def step_rewards(com_before: np.ndarray, com_after: np.ndarray, unstable: np.ndarray):
    """Walker-v0 reward and termination of one env step.

    Args:
        com_before, com_after: float [N] COM x before and after the step.
        unstable: bool [N], EvoGym reported the step unstable (state unchanged).

    Returns:
        (reward float [N], terminated bool [N], reached_goal bool [N]).
    """
    reward = com_after - com_before
    reward = np.where(unstable, reward - UNSTABLE_PENALTY, reward)
    reached = com_after > GOAL_X
    reward = np.where(reached, reward + 1.0, reward)
    return reward, unstable | reached, reached
