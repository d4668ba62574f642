"""EvoGym's tasks as data: its 19 tasks of fixed worlds and those with passive bodies that are
defined so far, by name (`get_task`, `task_names`).

A task (`EvoGymTask`) is its world (`voxtaichi.worlds`), the robot's start cell, EvoGym's time
limit, its sensors, its reward and its endings (`voxtaichi.tasks.rules`), all as EvoGym 2.0
defines them (`evogym/envs/*.py`), plus the paper's protocol around them: 5 env steps per
control step and a 0.05 penalty per control step. Every task also ends, with -3, on a step
EvoGym finds unstable.

Observations keep EvoGym's layout; where they are zero-padded to a grid's width (the
controller's input), the padding fills the block of point positions, so every other sensor
keeps its place. `TASK_VERSION` numbers the definitions: records name the task and its version.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Callable

import numpy as np

from voxtaichi.tasks import rules
from voxtaichi.tasks.arrays import _NUMPY, namespace
from voxtaichi.tasks.base import ACTION_REPEAT, CONTROL_PENALTY, Frame, StepOutcome
from voxtaichi.tasks.sensors import terrain_points
from voxtaichi.terrain import Terrain

TASK_VERSION = 1            # EvoGym 2.0.0's definitions
UNSTABLE_PENALTY = 3.0
DEFAULT_TASK = "Walker-v0"


class UnknownTaskError(ValueError):
    """A task name that is not one of the suite's (the message lists them)."""


@dataclasses.dataclass(frozen=True)
class EvoGymTask:
    """One of EvoGym's tasks as a `voxtaichi.tasks.Task` (see the module docstring).

    Attributes:
        name: EvoGym's name, e.g. "UpStepper-v0".
        terrain: the world's fixed voxels; start_cell: the robot's bottom-left cell.
        horizon: EvoGym's time limit in env steps.
        sensors: the observation, in order (`rules.ComVelocity`, ...).
        reward: the reward of one env step (`rules.Advance`, ...).
        endings: what else ends an episode, applied in order after the unstable penalty.
        passive: the world's passive bodies (`voxtaichi.scene.PassiveBody`, EvoGym's order),
            simulated with each robot; none in the fixed worlds.
        offsets: where the task moves its passive bodies by an offset drawn each episode
            (Catcher-v0's), its inclusive ranges ((x lo, x hi), (y lo, y hi)) in cells; the
            episode's seed draws it (`passive_for`).
    """

    name: str
    terrain: Terrain = dataclasses.field(repr=False)
    start_cell: tuple[int, int]
    horizon: int
    sensors: tuple
    reward: object
    endings: tuple = ()
    passive: tuple = dataclasses.field(default=(), repr=False)
    offsets: tuple | None = None
    version: int = TASK_VERSION
    action_repeat: int = ACTION_REPEAT
    control_penalty: float = CONTROL_PENALTY

    def passive_for(self, seed: int) -> tuple:
        """The passive bodies of the episode seeded `seed`: moved by the offset it draws
        (`numpy.random.default_rng(seed)`, x then y, each uniform over its range) where the
        task has `offsets`, else `passive`."""
        if self.offsets is None:
            return self.passive
        rng = np.random.default_rng(int(seed))
        (x_lo, x_hi), (y_lo, y_hi) = self.offsets
        dx, dy = int(rng.integers(x_lo, x_hi + 1)), int(rng.integers(y_lo, y_hi + 1))
        return tuple(body.moved(dx, dy) for body in self.passive)

    @property
    def needs_origin(self) -> bool:
        """Whether a part reads the orientation (which needs the start positions)."""
        return any(getattr(p, "needs_origin", False)
                   for p in self.sensors + self.endings + (self.reward,))

    def _fixed_width(self) -> int:
        return sum(s.width(0) for s in self.sensors if not getattr(s, "pads", False))

    def observation_dim(self, n_points: int) -> int:
        return sum(s.width(n_points) for s in self.sensors)

    def observation_mask(self, n_points: int, obs_dim: int) -> np.ndarray:
        """bool [obs_dim]: the entries of a padded observation that a robot of `n_points`
        points really has (the rest of the point block is zero padding)."""
        mask, at = np.zeros(obs_dim, bool), 0
        for sensor in self.sensors:
            width = (obs_dim - self._fixed_width()) if getattr(sensor, "pads", False) else sensor.width(0)
            mask[at:at + min(width, sensor.width(n_points))] = True
            at += width
        return mask

    def observation(self, frame: Frame, velocities, carry, obs_dim: int | None = None):
        width = (obs_dim or self.observation_dim(frame.positions.shape[1])) - self._fixed_width()
        parts = [s.read(frame, velocities, carry, width) for s in self.sensors]
        ops = namespace(frame.positions)
        obs = ops.concat(parts, axis=1) if len(parts) > 1 else parts[0]
        return obs.astype(np.float64) if ops is _NUMPY else obs   # NumPy: float64, as EvoGym's

    def start(self, frame: Frame, seeds: np.ndarray):
        carry = dict(self.reward.start(frame, seeds))
        if self.needs_origin:
            carry["origin"] = frame.positions
        return carry or None

    def step(self, before: Frame, after: Frame, unstable: np.ndarray, carry) -> StepOutcome:
        reward, carry = self.reward(before, after, carry or {})
        ops = namespace(reward)
        unstable = np.asarray(unstable, dtype=bool)
        reward = ops.where(ops.asarray(unstable, reward), reward - UNSTABLE_PENALTY, reward)
        terminated, info = unstable.copy(), {}
        for ending in self.endings:
            bonus, hit = ending(after, carry)
            reward = ops.where(ops.asarray(hit, reward), reward + bonus, reward)
            hit = ops.to_numpy(hit).astype(bool)
            info[ending.name] = info.get(ending.name, False) | hit
            terminated |= hit
        return StepOutcome(reward, terminated, carry or None, info)


# ---------------------------------------------------------------------- the suite
_BODY = (rules.ComVelocity(), rules.RelativePositions())
_UPRIGHT = rules.Tipped(math.pi / 2, 3 * math.pi / 2)


def _floor(world: str, objects: tuple[str, ...], sight: int, below: bool = True):
    from voxtaichi.worlds import world_objects
    named = world_objects(world)
    points = terrain_points(Terrain(tuple(named[o] for o in objects)).arrays())
    return rules.Elevations(objects, sight, below, points)


def _stairs(world, ground=("ground",)):
    """StairsBase's observation: velocity, orientation, points, the floor 5 columns around."""
    return (rules.ComVelocity(), rules.Orientation(), rules.RelativePositions(),
            _floor(world, ground, 5))


def _definitions() -> dict[str, dict]:
    platforms = tuple(f"platform_{i}" for i in range(1, 8))
    pose = (rules.Orientation(), rules.RelativePositions())
    shape = (rules.RelativePositions(),)
    return {
        "Walker-v0": dict(horizon=500, sensors=_BODY, reward=rules.Advance(),
                          endings=(rules.Reach(99, 1.0),)),
        "BidirectionalWalker-v0": dict(horizon=1000, sensors=_BODY + (rules.GoalSensor(),),
                                       reward=rules.Goals(), endings=(rules.AllGoals(),)),
        "UpStepper-v0": dict(horizon=600, sensors=_stairs("UpStepper-v0"), reward=rules.Advance(),
                             endings=(rules.Reach(69, 2.0),
                                      rules.Tipped(math.pi / 2 - math.pi / 12,
                                                   3 * math.pi / 2 + math.pi / 12))),
        "DownStepper-v0": dict(horizon=500, sensors=_stairs("DownStepper-v0"),
                               reward=rules.Advance(), endings=(rules.Reach(74, 2.0), _UPRIGHT)),
        "ObstacleTraverser-v0": dict(horizon=1000, sensors=_stairs("ObstacleTraverser-v0"),
                                     reward=rules.Advance(),
                                     endings=(rules.Reach(79, 2.0), _UPRIGHT)),
        "ObstacleTraverser-v1": dict(horizon=1000, sensors=_stairs("ObstacleTraverser-v1"),
                                     reward=rules.Advance(), endings=(rules.Reach(59, 2.0),)),
        "Hurdler-v0": dict(horizon=1000, sensors=_stairs("Hurdler-v0"), reward=rules.Advance(),
                           endings=(_UPRIGHT,)),
        "GapJumper-v0": dict(horizon=1000, sensors=_stairs("GapJumper-v0", platforms[:5]),
                             reward=rules.Advance(), endings=(rules.Below(4 * 0.1),)),
        "PlatformJumper-v0": dict(horizon=1000, sensors=_stairs("PlatformJumper-v0", platforms),
                                  reward=rules.Advance(), endings=(rules.Below(0.4), _UPRIGHT)),
        "Climber-v0": dict(horizon=400, sensors=_BODY, reward=rules.Advance(axis=1),
                           endings=(rules.Reach(86, 1.0, axis=1),)),
        "Climber-v2": dict(horizon=1000, sensors=(rules.ComVelocity(), rules.Orientation(),
                                                  rules.RelativePositions(),
                                                  _floor("Climber-v2", ("pipe",), 3, below=False)),
                           reward=rules.Advance(axis=1, sideways=0.2)),
        "Jumper-v0": dict(horizon=500, sensors=_BODY + (_floor("Jumper-v0", ("ground",), 2),),
                          reward=rules.Jump()),
        "Flipper-v0": dict(horizon=600, sensors=pose, reward=rules.Turn(),
                           endings=(rules.Below(1 * 0.1, penalty=0.0, axis=0, name="left_edge"),)),
        "Balancer-v0": dict(horizon=600, sensors=pose, reward=rules.Approach(17, 5.0)),
        "Balancer-v1": dict(horizon=600, sensors=pose, reward=rules.Approach(17.5, 6)),
        "AreaMaximizer-v0": dict(horizon=600, sensors=shape, reward=rules.ShapeArea(1)),
        "AreaMinimizer-v0": dict(horizon=600, sensors=shape, reward=rules.ShapeArea(-1)),
        "WingspanMazimizer-v0": dict(horizon=600, sensors=shape, reward=rules.Stretch(0)),
        "HeightMaximizer-v0": dict(horizon=500, sensors=shape, reward=rules.Stretch(1)),
    }


def _package(reward, horizon: int, endings=()) -> "Callable":
    """EvoGym's PackageBase tasks: robot velocity, package offset and velocity, points."""
    def define(spans):
        package = spans["package"]
        return dict(horizon=horizon, reward=reward(package), endings=endings,
                    sensors=(rules.ComVelocity(), rules.ObjectOffset("package", package),
                             rules.ObjectVelocity("package", package), rules.RelativePositions()))
    return define


def _beam(topple: bool) -> "Callable":
    """EvoGym's beam tasks: beam offset, robot and beam velocity, beam orientation, points."""
    def define(spans):
        beam = spans["beam"]
        return dict(horizon=1000, reward=rules.MoveBeam(beam, topple),
                    endings=(rules.ObjectLeftOf("beam", beam, 2, 1.0),),
                    sensors=(rules.ObjectOffset("beam", beam), rules.ComVelocity(),
                             rules.ObjectVelocity("beam", beam), rules.ObjectOrientation("beam", beam),
                             rules.RelativePositions()))
    return define


def _soft_floor(task: str, name: str, sight: int, below: bool, span):
    """`rules.Elevations` of a scene's soft terrain `name`: its fixed corners, and its points."""
    from voxtaichi.scene import soft_terrain
    from voxtaichi.worlds import scene_task_world

    body = next(b for b in scene_task_world(task)[2] if b.name == name)
    fixed = Terrain(soft_terrain([body]))
    return rules.Elevations((name,), sight, below, terrain_points(fixed.arrays()), (span,))


def _blocks_floor(spans):
    """Traverser's floor: its ground's corners and its blocks' points, where they are."""
    from voxtaichi.worlds import scene_task_world

    ground = scene_task_world("Traverser-v0")[0]
    return rules.Elevations(("ground", *spans), 5, True, terrain_points(ground.arrays()),
                            tuple(spans.values()))


def _scene_definitions() -> dict:
    """Definitions of the tasks with passive bodies, from the bodies' spans."""
    return {
        "BridgeWalker-v0": lambda spans: dict(
            horizon=500, reward=rules.Advance(), endings=(rules.Reach(60, 1.0),),
            sensors=(rules.ComVelocity(), rules.Orientation(), rules.RelativePositions())),
        "CaveCrawler-v0": lambda spans: dict(
            horizon=1000, reward=rules.Advance(), endings=(rules.Reach(69, 1.0),),
            sensors=_BODY + tuple(_soft_floor("CaveCrawler-v0", "terrain", 5, below, spans["terrain"])
                                  for below in (True, False))),
        "Climber-v1": lambda spans: dict(horizon=600, sensors=_BODY, reward=rules.Advance(axis=1),
                                         endings=(rules.Reach(65, 1.0, axis=1),)),
        "Catcher-v0": lambda spans: dict(
            horizon=400, reward=rules.Catch(spans["package"], 5.0),
            sensors=(rules.ObjectOffset("package", spans["package"]), rules.ComVelocity(),
                     rules.ObjectVelocity("package", spans["package"]),
                     rules.ObjectOrientation("package", spans["package"]), rules.RelativePositions())),
        "Traverser-v0": lambda spans: dict(
            horizon=600, reward=rules.Advance(), endings=(rules.Reach(59, 2.0),),
            sensors=(rules.ComVelocity(), rules.Orientation(), rules.RelativePositions(),
                     _blocks_floor(spans))),
        "Carrier-v0": _package(lambda p: rules.Carry(p, 3.0), 500, (rules.Reach(99, 1.0),)),
        "Carrier-v1": _package(rules.CarryToTable, 1000),
        "Pusher-v0": _package(lambda p: rules.Push(p), 500, (rules.Reach(99, 1.0),)),
        "Pusher-v1": _package(lambda p: rules.Push(p), 600, (rules.Reach(69, 1.0),)),
        "Thrower-v0": _package(rules.Throw, 300),
        "BeamToppler-v0": _beam(True),
        "BeamSlider-v0": _beam(False),
        "Lifter-v0": lambda spans: dict(
            horizon=300, reward=rules.Lift(spans["package"]),
            sensors=(rules.ComVelocity(), rules.ObjectOffset("package", spans["package"]),
                     rules.ObjectVelocity("package", spans["package"]),
                     rules.ObjectOrientation("package", spans["package"]), rules.RelativePositions())),
    }


@functools.cache
def _tasks() -> dict[str, EvoGymTask]:
    from voxtaichi.scene import spans
    from voxtaichi.worlds import (fixed_world_tasks, scene_task_offsets, scene_task_world,
                                  scene_world_tasks, task_world)
    definitions = _definitions()
    out = {}
    for name in fixed_world_tasks():
        terrain, start = task_world(name)
        out[name] = EvoGymTask(name=name, terrain=terrain, start_cell=start, **definitions[name])
    scene_definitions = _scene_definitions()
    for name in scene_world_tasks():
        if name in scene_definitions:
            terrain, start, passive = scene_task_world(name)
            out[name] = EvoGymTask(name=name, terrain=terrain, start_cell=start, passive=passive,
                                   offsets=scene_task_offsets(name),
                                   **scene_definitions[name](spans(passive)))
    return out


def task_names() -> tuple[str, ...]:
    """Every task's name, in EvoGym's order."""
    return tuple(_tasks())


def get_task(task) -> EvoGymTask:
    """The task named `task` (a task is returned as it is).

    Raises:
        UnknownTaskError: for a name that is not one of `task_names()` (listing them).
    """
    if not isinstance(task, str):
        return task
    tasks = _tasks()
    if task not in tasks:
        raise UnknownTaskError(f"unknown task {task!r}; the tasks are {', '.join(tasks)}")
    return tasks[task]
