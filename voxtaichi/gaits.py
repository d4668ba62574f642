"""Default open-loop gaits: action schedules that make most walkers move without training."""

from __future__ import annotations

import numpy as np


def travelling_wave(grid, n_control_steps: int, period: int = 4) -> np.ndarray:
    """A travelling wave: every cell oscillates between 0.6 and 1.6, its phase a quarter cycle
    behind the column to its left, so that most walkers move forward.

    Args:
        grid: (rows, cols) of the body grid.
        n_control_steps: number of control steps (each held for the action repeat).
        period: control steps per gait cycle.

    Returns:
        float64 [n_control_steps, rows * cols]: one action per grid cell in row-major order
        (as `voxtaichi.rollout_open_loop` takes them; non-actuator cells are ignored).

    Raises:
        ValueError: if `period` is not positive or `n_control_steps` is negative.
    """
    rows, cols = (int(s) for s in grid)
    if period <= 0:
        raise ValueError(f"period must be a positive number of control steps, got {period}")
    if n_control_steps < 0:
        raise ValueError(f"n_control_steps must be >= 0, got {n_control_steps}")
    k = np.arange(n_control_steps)[:, None]
    col = np.tile(np.arange(cols), rows)[None, :]
    return 1.1 + 0.5 * np.sin(2 * np.pi * (k / period - col / 4))
