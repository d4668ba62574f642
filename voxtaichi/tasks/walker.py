"""EvoGym's Walker-v0 task: observation, reward and termination, read from simulator state.

`WALKER` (a `Walker`) is the `voxtaichi.tasks.Task` every evaluator runs by default; the
functions below are its parts. Written once for every driver: each function runs on NumPy
arrays (`voxtaichi.rollout`, `voxtaichi.gym`) and on torch tensors (`voxtaichi.autograd`, where
the reward and the observation are differentiable functions of the simulated state), through
`voxtaichi.tasks.arrays` (whose `namespace`, `reported`, `row_mean` and `center_of_mass` are
importable from here too). Bookkeeping that is never differentiated (point counts, which
robots are still running, env-step counts) is NumPy in both.

All functions are vectorised over a batch of robots with padded points; `n_points` [N] says how
many entries of each row are real. Values follow EvoGym's Python API exactly: positions are
reported as (x / 0.1) * 0.1 and means are plain left-to-right sums divided by n.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from voxtaichi.bodies import ROBOT_START, grid_capacity
from voxtaichi.physics.constants import VOXEL_SIZE
from voxtaichi.tasks.arrays import center_of_mass, namespace
from voxtaichi.tasks.base import Frame
from voxtaichi.tasks.suite import ACTION_REPEAT, CONTROL_PENALTY, UNSTABLE_PENALTY, EvoGymTask, get_task
from voxtaichi.terrain import FLAT, Terrain

GOAL_X = 99 * VOXEL_SIZE        # episode ends with a bonus once the COM passes it
GOAL_BONUS = 1.0
MAX_ENV_STEPS = 500             # Walker-v0's time limit


# ---------------------------------------------------------------------- observation
def observation_dim(n_points: int) -> int:
    """Width of a Walker-v0 observation of a robot with `n_points` points: COM velocity (2)
    and every point's position relative to the COM (2 each)."""
    return 2 + 2 * int(n_points)


def grid_observation_dim(grid) -> int:
    """The observation width padded to a full (rows, cols) grid: 34 for 3x3 (the paper's MLP
    input)."""
    return observation_dim(grid_capacity(grid)[0])


def observation(positions, velocities, n_points: np.ndarray, obs_dim: int | None = None):
    """Walker-v0 observation [N, obs_dim] (default 2 + 2P), zero-padded (e.g. to 34 for 3x3):
    COM velocity (x, y), then point positions relative to the COM, all x then all y.
    Differentiable in positions and velocities for torch tensors."""
    return WALKER.observation(Frame(positions, n_points), velocities, None, obs_dim)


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
    zeros = ops.zeros(len(com_after), com_after)
    before = Frame(None, np.zeros(len(com_after), int), ops.concat([com_before[:, None],
                                                                     zeros[:, None]], axis=1))
    after = Frame(None, before.n_points, ops.concat([com_after[:, None], zeros[:, None]], axis=1))
    outcome = WALKER.step(before, after, unstable, None)
    return outcome.reward, outcome.terminated, outcome.info["reached_goal"]


def Walker(terrain: Terrain = FLAT, start_cell: tuple[int, int] = ROBOT_START) -> EvoGymTask:
    """Walker-v0's observation, reward and termination on another world (`terrain`, robot at
    `start_cell`); with the defaults, Walker-v0 itself."""
    if terrain == FLAT and tuple(start_cell) == ROBOT_START:
        return WALKER
    return dataclasses.replace(WALKER, name="Walker-v0 (custom world)", terrain=terrain,
                               start_cell=tuple(start_cell))


WALKER = get_task("Walker-v0")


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
