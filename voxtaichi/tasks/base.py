"""What an evaluator needs from a task (`Task`), and the one episode tally every task shares.

A task is brax's `Env` without the physics: the world it runs in (`terrain`, loaded by the
simulator like the bodies), what a controller observes, and each env step's reward and
termination, read from the simulated state. The simulator never sees a task; the evaluators
(`voxtaichi.rollout`, `voxtaichi.autograd.episode`, `voxtaichi.gym`) take one, Walker-v0
(`voxtaichi.tasks.walker.WALKER`) by default. Rewards are functions of the centre of mass as
EvoGym reports it, so a task is written once for NumPy arrays and torch tensors.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np

from voxtaichi.tasks.arrays import center_of_mass, namespace
from voxtaichi.terrain import Terrain


ACTION_REPEAT = 5           # the paper's env steps per control step
CONTROL_PENALTY = 0.05      # the paper's penalty per control step (not part of EvoGym's tasks)


def protocol(task) -> tuple[int, float]:
    """(action repeat, control penalty) of `task`: its own, or the paper's 5 and 0.05 for a
    task that names none."""
    return (getattr(task, "action_repeat", ACTION_REPEAT),
            getattr(task, "control_penalty", CONTROL_PENALTY))


class Frame:
    """A batch of robots at one moment, as a task reads it: internal positions [N, P, 2] (NumPy
    or torch), the robot's real points per row (in a scene its passive bodies' points follow,
    `object_points`), and the robot's centre of mass as EvoGym reports it (computed once, when
    first read: observations of most tasks never read it)."""

    def __init__(self, positions, n_points: np.ndarray, com=None):
        self.positions = positions
        self.n_points = np.asarray(n_points)
        self._com = com

    @property
    def com(self):
        if self._com is None:
            self._com = center_of_mass(self.positions, self.n_points)
        return self._com

    def object_points(self, values, span: "Span"):
        """A passive body's rows [N, count, 2] of `values` [N, P, 2] (the positions, or the
        velocities): its points follow the robot's, `span.offset` further on."""
        ops = namespace(values)
        index = self.n_points[:, None] + span.offset + np.arange(span.count)[None, :]
        index = np.ascontiguousarray(np.broadcast_to(index[..., None], index.shape + (2,)))
        return ops.take_along(values, ops.asarray(index, values), axis=1)

    def object_com(self, span: "Span"):
        """A passive body's centre of mass [N, 2], as EvoGym's tasks compute it."""
        counts = np.full(len(self.n_points), span.count)
        return center_of_mass(self.object_points(self.positions, span), counts)


class Span(NamedTuple):
    """Where a scene's passive body lies among a robot's points: `offset` points after the
    robot's last, `count` points."""
    offset: int
    count: int


class StepOutcome(NamedTuple):
    """A task's verdict on one env step of every robot.

    Attributes:
        reward: float [N] (array or tensor, like the positions given).
        terminated: bool [N] NumPy: the step ended the episode.
        carry: what the task keeps between steps: a dict of [N, ...] arrays (or None).
        info: dict of NumPy [N] arrays describing the step (e.g. Walker's `reached_goal`).
    """

    reward: Any
    terminated: np.ndarray
    carry: Any
    info: dict


class Task(Protocol):
    """A task: its world, its observation, and its reward and termination per env step.

    Attributes:
        name: the task's name (EvoGym's, e.g. "Walker-v0"), as records and the CLI give it.
        version: the version of its definition (recorded with every result).
        terrain: the fixed voxels the robots move on (`voxtaichi.terrain.Terrain`).
        start_cell: the world cell (x, y) of each robot's bottom-left voxel at the start.
        horizon: EvoGym's time limit in env steps.
    """

    name: str
    version: int
    terrain: Terrain
    start_cell: tuple[int, int]
    horizon: int

    def observation_dim(self, n_points: int) -> int:
        """Width of the observation of a robot with `n_points` points."""

    def observation(self, frame: Frame, velocities, carry, obs_dim: int | None = None):
        """Observations [N, obs_dim] (the point block zero-padded) of `frame`, with velocities
        [N, P, 2] and the task's carry."""

    def start(self, frame: Frame, seeds: np.ndarray):
        """The carry at the start of an episode (None if the task keeps nothing); `seeds`
        int [N] are the episodes' seeds, the source of the task's random elements."""

    def step(self, before: Frame, after: Frame, unstable: np.ndarray, carry) -> StepOutcome:
        """One env step's outcome; `unstable` bool [N]: EvoGym's instability test stopped the
        step (the robot did not move)."""


def select(mask, new, old):
    """`new` where `mask` (bool [N]) is true, else `old`: arrays, tensors or dicts of them."""
    if isinstance(old, dict):
        return {key: select(mask, new[key], old[key]) for key in old}
    ops = namespace(old)
    mask = ops.asarray(mask, old) if isinstance(mask, np.ndarray) else mask
    return ops.where(mask.reshape((-1,) + (1,) * (old.ndim - 1)), new, old)


def detach(carry):
    """The carry cut from the torch graph (arrays are returned as they are)."""
    if isinstance(carry, dict):
        return {key: detach(value) for key, value in carry.items()}
    return carry.detach() if hasattr(carry, "detach") else carry


class Episodes:
    """Episodes of `task` for a batch of robots, advanced one env step at a time.

    The one place where an env step's outcome is tallied: positions reported after the step
    (unchanged where EvoGym found it unstable), centre of mass, the task's reward, carry and
    termination, fitness and the per-control-step penalty. Robots that terminated are frozen.
    Works on NumPy arrays and on torch tensors alike (fitness then backpropagates).

    Args:
        task: the task that scores the episodes.
        positions: float [N, P, 2] internal positions at the start.
        n_points: int [N] the robots' own points per row (a scene's passive bodies follow them).
        seeds: int [N] each episode's seed (the task's random elements; default 0).

    Attributes:
        positions: float [N, P, 2] internal positions as last reported.
        com: float [N, 2] centre of mass as last reported.
        carry: the task's carry as of each robot's last live step.
        fitness: float64 [N] rewards so far minus the control penalties.
        live: bool [N] (NumPy) robots whose episode has not terminated.
        env_steps: int64 [N] (NumPy) env steps each robot has taken.
        info: the task's step info of the last step (its ``StepOutcome.info``).
    """

    def __init__(self, task: Task, positions, n_points: np.ndarray, seeds=None):
        self.task = task
        self.ops = namespace(positions)
        self.n_points = np.asarray(n_points)
        self.seeds = np.zeros(len(self.n_points), np.int64) if seeds is None else np.asarray(seeds)
        self.positions = positions
        frame = Frame(positions, self.n_points)
        self.com = frame.com
        self.carry = task.start(frame, self.seeds)
        self.fitness = self.ops.zeros(len(self.n_points), positions, np.float64)
        self.live = np.ones(len(self.n_points), dtype=bool)
        self.env_steps = np.zeros(len(self.n_points), dtype=np.int64)
        self.info: dict = {}

    def restart(self, mask: np.ndarray, positions: np.ndarray, seeds=None) -> None:
        """Start the robots where ``mask`` is true over from ``positions`` float [N, P, 2] (their
        rows) and ``seeds`` (int [N], default: unchanged), as a new tally of them would (NumPy
        arrays: the Gymnasium envs' resets)."""
        mask = np.asarray(mask, dtype=bool)
        if seeds is not None:
            self.seeds = np.where(mask, np.asarray(seeds), self.seeds)
        fresh = Episodes(self.task, positions, self.n_points, self.seeds)
        self.positions = np.where(mask[:, None, None], fresh.positions, self.positions)
        self.com = np.where(mask[:, None], fresh.com, self.com)
        if self.carry is not None:
            self.carry = select(mask, fresh.carry, self.carry)
        self.fitness = np.where(mask, 0.0, self.fitness)
        self.live |= mask
        self.env_steps[mask] = 0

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
        after = Frame(positions, self.n_points)
        outcome = self.task.step(Frame(self.positions, self.n_points, self.com), after,
                                 ~completed, self.carry)
        reward, self.info = outcome.reward, outcome.info
        live = ops.asarray(alive, reward)
        self.fitness = ops.where(live, self.fitness + reward, self.fitness)
        self.positions = ops.where(live[:, None, None], positions, self.positions)
        self.com = ops.where(live[:, None], after.com, self.com)
        if outcome.carry is not None:
            self.carry = select(alive, outcome.carry, self.carry)
        self.env_steps += alive
        ended = alive & outcome.terminated
        self.live = alive & ~outcome.terminated
        return reward, alive, ended

    def detach(self):
        """Cut the torch graph at the current positions, centre of mass and carry (truncated
        backpropagation through time; the fitness so far keeps its graph)."""
        self.positions, self.com = self.positions.detach(), self.com.detach()
        self.carry = detach(self.carry)

    def observation(self, velocities, obs_dim: int | None = None, positions=None):
        """The task's observation of every robot (at `positions`, default the last reported)."""
        frame = Frame(self.positions if positions is None else positions, self.n_points)
        return self.task.observation(frame, velocities, self.carry, obs_dim)

    def end_control_step(self, in_control: np.ndarray, penalty: float):
        """Subtract `penalty` from every robot that was live when the control step began."""
        live = self.ops.asarray(in_control, self.fitness)
        self.fitness = self.ops.where(live, self.fitness - penalty, self.fitness)
