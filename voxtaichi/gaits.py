"""Default open-loop gaits: action schedules that make most walkers move without training."""

from __future__ import annotations

import numpy as np

from voxtaichi.perturbation import COUNT, RELATIVE, perturbed
from voxtaichi.physics.constants import ACTION_HIGH, ACTION_LOW


def travelling_wave(grid, n_control_steps: int, period: int = 4, direction: int = 1,
                    axis: str = "col") -> np.ndarray:
    """A travelling wave: every cell oscillates between 0.6 and 1.6, its phase a quarter cycle
    behind the column to its left, so that most walkers move forward.

    Args:
        grid: (rows, cols) of the body grid.
        n_control_steps: number of control steps (each held for the action repeat).
        period: control steps per gait cycle.
        direction: +1 (phase lags by a quarter cycle per column or row) or -1 (leads).
        axis: "col" (the wave runs along the columns, left to right) or "row" (top to bottom).

    Returns:
        float64 [n_control_steps, rows * cols]: one action per grid cell in row-major order
        (as `voxtaichi.rollout_open_loop` takes them; non-actuator cells are ignored).

    Raises:
        ValueError: if `period` is not positive, `n_control_steps` is negative, or `direction` or
            `axis` is not one of the above.
    """
    rows, cols = (int(s) for s in grid)
    if period <= 0:
        raise ValueError(f"period must be a positive number of control steps, got {period}")
    if n_control_steps < 0:
        raise ValueError(f"n_control_steps must be >= 0, got {n_control_steps}")
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction}")
    if axis not in ("col", "row"):
        raise ValueError(f"axis must be 'col' or 'row', got {axis!r}")
    k = np.arange(n_control_steps)[:, None]
    rank = np.tile(np.arange(cols), rows) if axis == "col" else np.repeat(np.arange(rows), cols)
    mid, half = (ACTION_LOW + ACTION_HIGH) / 2, (ACTION_HIGH - ACTION_LOW) / 2
    return mid + half * np.sin(2 * np.pi * (k / period - direction * rank[None, :] / 4))


GAIT_PERIODS = (2, 4, 8)


def gait_family(periods=GAIT_PERIODS) -> list[dict]:
    """The travelling waves `screen_gaits` tries: every period, both directions, both axes.

    Returns:
        list of keyword dicts for `travelling_wave` (period, direction, axis); 12 by default.
    """
    return [dict(period=int(p), direction=d, axis=a) for p in periods for d in (1, -1) for a in ("col", "row")]


def screen_gaits(bodies, periods=GAIT_PERIODS, batch_size: int = 1024, precision: str = "f64",
                 arch: str = "cpu", progress: bool = False, task="Walker-v0") -> dict:
    """A cheap proxy of a body's potential: its best Walker-v0 fitness over `gait_family`.

    No controller is trained: each body runs one full open-loop episode of `task` (its horizon:
    Walker-v0's 500 env steps) per gait,
    so a body that walks under some travelling wave ranks high. Results do not depend on
    `batch_size` (robots are simulated independently).

    Args:
        bodies: int [N, R, C] material grids.

    Returns:
        dict: fitness float64 [N] (best over the gaits), gait int [N] (index into
        `gait_family(periods)`), all float64 [N, G] (every gait's fitness), env_steps int [N]
        (the best gait's episode length: shorter than the horizon where the task ended it).
    """
    from voxtaichi.rollout import rollout_open_loop

    bodies = np.asarray(bodies)
    family = gait_family(periods)
    task, n_ctrl = _task_and_control_steps(task)
    fitness = np.empty((len(bodies), len(family)))
    env_steps = np.empty((len(bodies), len(family)), np.int64)
    tasks = [(g, start) for g in range(len(family)) for start in range(0, len(bodies), batch_size)]
    if progress:
        from tqdm import tqdm
        tasks = tqdm(tasks, desc="gait screen", unit="batch")
    for g, start in tasks:
        chunk = bodies[start:start + batch_size]
        wave = travelling_wave(bodies.shape[1:], n_ctrl, **family[g])
        out = rollout_open_loop(chunk, np.broadcast_to(wave, (len(chunk),) + wave.shape),
                                precision=precision, arch=arch, task=task)
        fitness[start:start + len(chunk), g] = out["fitness"]
        env_steps[start:start + len(chunk), g] = out["env_steps"]
    best = np.argmax(fitness, axis=1) if len(bodies) else np.zeros(0, np.int64)
    rows = np.arange(len(bodies))
    return dict(fitness=fitness[rows, best], gait=best, all=fitness,
                env_steps=env_steps[rows, best])


def _task_and_control_steps(task):
    """The task and the control steps of its full horizon."""
    from voxtaichi.tasks.base import protocol
    from voxtaichi.tasks.suite import get_task

    task = get_task(task)
    return task, -(-task.horizon // protocol(task)[0])


def perturbed_gaits(bodies, gaits, n: int = COUNT, scale: float = RELATIVE, seed: int = 0,
                    periods=GAIT_PERIODS, batch_size: int = 1024, precision: str = "f64",
                    arch: str = "cpu", task="Walker-v0") -> np.ndarray:
    """float64 [N, n]: each body's gait re-run under n round-off perturbations of its actions.

    Whether a screened value is the body's or a lucky draw of a chaotic episode (the
    perturbations are `voxtaichi.perturbation.perturbed`'s, keyed by the actions, so bodies
    sharing a gait share them). Does not depend on `batch_size`.

    Args:
        bodies: int [N, R, C] material grids.
        gaits: int [N] each body's gait, an index into `gait_family(periods)` (e.g. the
            screen's best, `screen_gaits(...)["gait"]`).
    """
    from voxtaichi.rollout import rollout_open_loop

    bodies, gaits = np.asarray(bodies), np.asarray(gaits, np.int64)
    family = gait_family(periods)
    task, n_ctrl = _task_and_control_steps(task)
    waves = {int(g): perturbed(travelling_wave(bodies.shape[1:], n_ctrl, **family[g]), n, scale, seed)
             for g in np.unique(gaits)}                  # one set of perturbed actions a gait
    fitness = np.empty((len(bodies), n))
    per_batch = max(1, batch_size // max(n, 1))
    for start in range(0, len(bodies) if n else 0, per_batch):
        chunk = np.arange(start, min(start + per_batch, len(bodies)))
        actions = np.concatenate([waves[int(gaits[i])] for i in chunk])
        out = rollout_open_loop(np.repeat(bodies[chunk], n, axis=0), actions, precision=precision,
                                arch=arch, task=task)
        fitness[chunk] = np.asarray(out["fitness"], np.float64).reshape(len(chunk), n)
    return fitness


def rank_screen(morphology_ids, bodies, screened: dict, periods=GAIT_PERIODS, perturbed_fitness=None):
    """The gait screen as a ranking: one row per body, best first (ties: lower id first).

    Args:
        morphology_ids: int [N] ids of `bodies`.
        bodies: int [N, R, C] material grids.
        screened: what `screen_gaits(bodies, periods)` returned.
        perturbed_fitness: optionally float [N, n], `perturbed_gaits` of the best gaits.

    Returns:
        pandas DataFrame indexed by rank (1 = best) with columns morphology_id, body (CLI
        text), fitness (best over the gaits) and gait (its parameters, e.g.
        "period=4 direction=1 axis=col"); with `perturbed_fitness`, also robust_fitness (the
        median under the perturbations), perturbed_low and perturbed_high.
    """
    import pandas as pd

    from voxtaichi.morphology import format_body

    family = gait_family(periods)
    table = pd.DataFrame(dict(
        morphology_id=np.asarray(morphology_ids, np.int64),
        body=[format_body(b) for b in bodies], fitness=screened["fitness"],
        gait=[" ".join(f"{k}={v}" for k, v in family[g].items()) for g in screened["gait"]]))
    if perturbed_fitness is not None:
        values = np.asarray(perturbed_fitness, np.float64)
        table = table.assign(robust_fitness=np.median(values, axis=1), perturbed_low=values.min(axis=1),
                             perturbed_high=values.max(axis=1))
    table = table.sort_values(["fitness", "morphology_id"], ascending=[False, True],
                              ignore_index=True)
    table.index = pd.RangeIndex(1, len(table) + 1, name="rank")
    return table
