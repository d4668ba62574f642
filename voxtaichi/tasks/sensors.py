"""What EvoGym's tasks observe and measure, computed as EvoGym 2.0 computes it.

Each function is vectorised over a batch of robots with padded points (`n_points` [N] real
points per row) and follows the expression of EvoGym's Python helpers (`evogym/envs/base.py`)
or its C++ (`Environment::object_orientation_at_time`), so observations and rewards agree with
EvoGym's to round-off:

- `com_velocity`, `relative_positions`: `get_vel_com_obs`, `get_relative_pos_obs`;
- `orientation`: the object's rotation since the episode began, in [0, 2 pi);
- `elevations`: `get_floor_obs` / `get_ceil_obs`, the terrain's distance below (above) the
  centre of mass in 2 s + 1 columns around it;
- `hull_area`, `span`: the shape tasks' convex-hull area (EvoGym's Jarvis march) and extent.

Those that are smooth in the state (velocity, relative positions, orientation, span) run on
torch tensors too; the terrain and hull measures are NumPy (piecewise constant or discrete).
"""

from __future__ import annotations

import numpy as np

from voxtaichi.physics.constants import VOXEL_SIZE
from voxtaichi.tasks.arrays import namespace, reported, row_mean, row_sum

SIGHT_RANGE = 5          # EvoGym's default reach of the terrain sensors, in voxels
PI = 3.1415926           # the value of pi EvoGym's orientation uses


def com_velocity(velocities, n_points: np.ndarray):
    """Centre-of-mass velocity [N, 2] as EvoGym reports it."""
    return row_mean(velocities / VOXEL_SIZE, n_points) * VOXEL_SIZE


def relative_positions(positions, n_points: np.ndarray, width: int):
    """Point positions relative to the centre of mass [N, width]: every real point's x, then
    every y, then zeros (EvoGym's layout, padded to `width` >= 2 n_points)."""
    ops = namespace(positions)
    n, p = positions.shape[:2]
    scaled = positions / VOXEL_SIZE
    rel = (scaled - row_mean(scaled, n_points)[:, None, :]) * VOXEL_SIZE
    counts = np.asarray(n_points)[:, None]
    col = np.arange(width)[None, :]
    index = np.where(col < counts, col, np.where(col < 2 * counts, p + col - counts, 2 * p))
    source = ops.concat([rel[..., 0], rel[..., 1], ops.zeros((n, 1), rel)], axis=1)
    return ops.take_along(source, ops.asarray(index, source), axis=1)


def eigen_row_sum(values, n_points: np.ndarray):
    """Sum over the point axis (axis 1) of [N, P, 2] as Eigen 3.4 sums a matrix's rows
    (`rowwise().sum()`, EvoGym's centre of mass in C++): the first point, then groups of four
    summed pairwise, then the rest one by one; the grouping follows each row's point count."""
    ops = namespace(values)
    n_points = np.asarray(n_points)
    grouped_until = (n_points - 1) & ~3
    total = values[:, 0]
    for i in range(1, values.shape[1], 4):
        block = range(i, min(i + 4, values.shape[1]))
        if len(block) == 4:
            quad = (values[:, i] + values[:, i + 1]) + (values[:, i + 2] + values[:, i + 3])
            use = ops.asarray(i < grouped_until, values)[:, None]
            total = ops.where(use, total + quad, total)
        for j in block:
            one = ops.asarray((i >= grouped_until) & (j < n_points), values)[:, None]
            total = ops.where(one, total + values[:, j], total)
    return total


def orientation(positions, origin, n_points: np.ndarray):
    """The robot's orientation [N] in radians, counter-clockwise in [0, 2 pi): the angle of each
    point about the centre of mass since `origin` (positions at the episode's start), averaged
    with weights of their distance from the centre at the start, as EvoGym estimates it."""
    ops = namespace(positions)
    real = ops.asarray(np.arange(positions.shape[1])[None, :] < np.asarray(n_points)[:, None],
                       positions)
    counts = ops.counts(n_points, positions)[:, None]
    new = positions - (eigen_row_sum(positions, n_points) / counts)[:, None, :]
    old = origin - (eigen_row_sum(origin, n_points) / counts)[:, None, :]
    mag_new = ops.sqrt(new[..., 0] * new[..., 0] + new[..., 1] * new[..., 1])
    mag_old = ops.sqrt(old[..., 0] * old[..., 0] + old[..., 1] * old[..., 1])
    unit_new = new / ops.where(mag_new > 0, mag_new, 1.0)[..., None]
    unit_old = old / ops.where(mag_old > 0, mag_old, 1.0)[..., None]
    dot = unit_new[..., 0] * unit_old[..., 0] + unit_new[..., 1] * unit_old[..., 1]
    dot = ops.where(mag_new * mag_old < 1e-7, 0.99999, dot)
    dot = ops.where(dot > 1.0, 0.99999, ops.where(dot < -1.0, -0.99999, dot))
    angles = ops.where(real, ops.arccos(dot) * mag_old, 0.0)
    average = row_sum(angles, n_points) / row_sum(ops.where(real, mag_old, 0.0), n_points)
    cross = unit_new[..., 0] * unit_old[..., 1] - unit_new[..., 1] * unit_old[..., 0]
    turned = row_sum(ops.where(real, cross, 0.0), n_points) > 0
    return ops.where(turned, 2 * PI - average, average)


def terrain_points(terrain_arrays) -> np.ndarray:
    """The distinct corner points [M, 2] of a terrain's voxels, in voxel units as EvoGym's
    sensors read them (internal position / 0.1)."""
    corners = np.asarray(terrain_arrays.corners, np.float64)
    return np.unique(corners.reshape(-1, 2) / VOXEL_SIZE, axis=0)


def _numpy(values) -> np.ndarray:
    """float64 NumPy values of arrays or tensors (the sensors computed outside the graph)."""
    return np.asarray(namespace(values).to_numpy(values), np.float64)


def elevations(positions, n_points: np.ndarray, points: np.ndarray, sight: int, below: bool,
               sight_range: float = SIGHT_RANGE) -> np.ndarray:
    """EvoGym's floor (``below``) or ceiling observation [N, 2 sight + 1], NumPy float64.

    For each voxel column from `sight` left to `sight` right of the centre of mass: the
    vertical distance from the centre of mass to the highest terrain point below it (the
    lowest above it), at most `sight_range` voxels, times 0.1.

    Args:
        positions: internal positions [N, P, 2]; points: terrain points [M, 2] in voxel units
            (`terrain_points`), or [N, M, 2] each robot's own (a scene's soft terrain moves).
    """
    pos = _numpy(positions)
    com = row_mean(pos / VOXEL_SIZE, n_points)                           # voxel units
    points = points if points.ndim == 3 else points[None]
    px, py = points[..., 0], points[..., 1]
    near = ((px > com[:, :1] - (sight + 0.5)) & (px < com[:, :1] + (sight + 0.5))
            & ((py < com[:, 1:]) if below else (py > com[:, 1:])))
    sign = -1.0 if below else 1.0
    out = np.zeros((len(pos), 2 * sight + 1)) + sign * sight_range + com[:, 1:]
    for k, i in enumerate(range(-sight, sight + 1)):
        window = near & (px > com[:, :1] + (i - 0.5)) & (px < com[:, :1] + (i + 0.5))
        heights = np.where(window, py, -np.inf if below else np.inf)
        extreme = heights.max(axis=1) if below else heights.min(axis=1)
        out[:, k] = np.where(window.any(axis=1), extreme, out[:, k])
    gap = com[:, 1:] - out if below else out - com[:, 1:]
    return np.clip(gap, 0, sight_range) * VOXEL_SIZE


def hull_area(positions, n_points: np.ndarray) -> np.ndarray:
    """Area [N] of the convex hull of each robot's reported points, NumPy float64: EvoGym's
    Jarvis march (from the leftmost point, exact comparisons) and its shoelace sum, run for
    the whole batch at once."""
    pts = reported(_numpy(positions))
    n_points = np.asarray(n_points)
    rows = np.arange(len(pts))
    x = pts[..., 0]
    real = np.arange(pts.shape[1])[None, :] < n_points[:, None]
    leftmost = np.argmax(real & (x == np.where(real, x, np.inf).min(axis=1, keepdims=True)), axis=1)
    first = pts[rows, leftmost]
    on_hull = first.copy()
    area = np.zeros(len(pts))
    running = np.ones(len(pts), bool)
    for _ in range(pts.shape[1] + 1):
        end = pts[:, 0].copy()
        for j in range(1, pts.shape[1]):
            s = pts[:, j]
            same = (end[:, 0] == on_hull[:, 0]) & (end[:, 1] == on_hull[:, 1])
            ccw = ((end[:, 1] - s[:, 1]) * (on_hull[:, 0] - s[:, 0])
                   >= (on_hull[:, 1] - s[:, 1]) * (end[:, 0] - s[:, 0]))
            take = (j < n_points) & (same | ~ccw)
            end = np.where(take[:, None], s, end)
        term = on_hull[:, 0] * end[:, 1] - end[:, 0] * on_hull[:, 1]
        area = np.where(running, area + term, area)
        on_hull = np.where(running[:, None], end, on_hull)
        running &= ~((end[:, 0] == first[:, 0]) & (end[:, 1] == first[:, 1]))
        if not running.any():
            break
    return 0.5 * area


def span(positions, n_points: np.ndarray, axis: int):
    """Extent [N] of each robot's reported points along `axis` (0: x, the wingspan; 1: y)."""
    ops = namespace(positions)
    values = reported(positions)[..., axis]
    real = ops.asarray(np.arange(values.shape[1])[None, :] < np.asarray(n_points)[:, None], values)
    high = ops.where(real, values, -np.inf).max(1)
    low = ops.where(real, values, np.inf).min(1)
    high = high.values if hasattr(high, "values") else high
    low = low.values if hasattr(low, "values") else low
    return high - low
