"""The parts EvoGym's tasks are made of: sensors (what a controller observes), rewards (what
an env step earns) and endings (what ends an episode, with a bonus or a penalty).

Each part is a small frozen dataclass; `voxtaichi.tasks.suite` assembles EvoGym's tasks from
them as data. Every expression follows EvoGym 2.0's task code (`evogym/envs/*.py`) term for term,
in its order of operations, so the rewards agree with EvoGym's to round-off. A part reads a
`Frame` (positions and centre of mass) and the task's carry (a dict of [N, ...] arrays: the
start positions under "origin", and whatever a reward keeps, such as Flipper's turns).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from voxtaichi.physics.constants import VOXEL_SIZE
from voxtaichi.tasks import sensors
from voxtaichi.tasks.arrays import namespace
from voxtaichi.tasks.base import Frame, Span

GOAL_RANGE = (20, 50)     # BidirectionalWalker-v0's goals: cells drawn from [20, 50)
GOAL_TRAVEL = 100         # ... until the robot must travel at least this many cells
GOAL_FIRST = 35           # ... starting from this cell
GOAL_REACHED = 2 * VOXEL_SIZE


def orientation(frame: Frame, carry: dict):
    """The frame's orientation [N] (computed once per frame)."""
    if not hasattr(frame, "_orientation"):
        frame._orientation = sensors.orientation(frame.positions, carry["origin"], frame.n_points)
    return frame._orientation


def _as_output(values, like):
    """NumPy sensor output as an array of `like`'s kind (a constant tensor for torch)."""
    return namespace(like).asarray(values, like)


# ---------------------------------------------------------------------- sensors
@dataclasses.dataclass(frozen=True)
class ComVelocity:
    """The centre of mass's velocity (x, y)."""

    def describe(self) -> str:
        return "COM velocity (2)"

    def width(self, n_points: int) -> int:
        return 2

    def read(self, frame, velocities, carry, width):
        return sensors.com_velocity(velocities, frame.n_points)


@dataclasses.dataclass(frozen=True)
class Orientation:
    """The robot's orientation (one value, radians in [0, 2 pi))."""

    needs_origin = True

    def describe(self) -> str:
        return "orientation (1)"

    def width(self, n_points: int) -> int:
        return 1

    def read(self, frame, velocities, carry, width):
        return orientation(frame, carry)[:, None]


@dataclasses.dataclass(frozen=True)
class RelativePositions:
    """Every point's position relative to the centre of mass: the block zero-padding fills."""

    pads = True

    def describe(self) -> str:
        return "points relative to the COM (2 per point)"

    def width(self, n_points: int) -> int:
        return 2 * int(n_points)

    def read(self, frame, velocities, carry, width):
        return sensors.relative_positions(frame.positions, frame.n_points, width)


@dataclasses.dataclass(frozen=True)
class Elevations:
    """The terrain below (floor) or above (ceiling) the centre of mass, in the 2 sight + 1
    columns around it; `points` are the sensed objects' fixed corners (voxel units), `moving`
    where the sensed passive bodies' points lie (soft terrain, loose blocks: they move)."""

    objects: tuple[str, ...]
    sight: int
    below: bool
    points: np.ndarray = dataclasses.field(compare=False, repr=False, default=None)
    moving: tuple[Span, ...] = ()

    def describe(self) -> str:
        side = "floor" if self.below else "ceiling"
        return f"{side} in {2 * self.sight + 1} columns ({2 * self.sight + 1})"

    def width(self, n_points: int) -> int:
        return 2 * self.sight + 1

    def read(self, frame, velocities, carry, width):
        points = self.points
        if self.moving:
            ops = namespace(frame.positions)
            moving = [np.asarray(ops.to_numpy(frame.object_points(frame.positions, span)), np.float64)
                      / VOXEL_SIZE for span in self.moving]
            points = np.concatenate([np.broadcast_to(points, (len(moving[0]),) + points.shape),
                                     *moving], 1)
        return _as_output(sensors.elevations(frame.positions, frame.n_points, points,
                                             self.sight, self.below), frame.positions)


@dataclasses.dataclass(frozen=True)
class GoalSensor:
    """BidirectionalWalker's goal: the index of the goal shown, its x and its distance from
    the centre of mass's x (EvoGym shows the goal that was current before the last step)."""

    def describe(self) -> str:
        return "goal index, goal x, goal x - COM x (3)"

    def width(self, n_points: int) -> int:
        return 3

    def read(self, frame, velocities, carry, width):
        ops = namespace(frame.positions)
        shown = np.minimum(carry["shown"], carry["goals"].shape[1] - 1)
        goal_x = _as_output(np.take_along_axis(carry["goals"], shown[:, None], 1)[:, 0]
                            * VOXEL_SIZE, frame.com)
        index = _as_output(carry["shown"].astype(np.float64), frame.com)
        return ops.concat([index[:, None], goal_x[:, None], (goal_x - frame.com[:, 0])[:, None]],
                          axis=1)


@dataclasses.dataclass(frozen=True)
class ObjectOffset:
    """A passive body's centre of mass relative to the robot's (x, y)."""

    name: str
    span: Span

    def describe(self) -> str:
        return f"{self.name} COM - robot COM (2)"

    def width(self, n_points: int) -> int:
        return 2

    def read(self, frame, velocities, carry, width):
        return frame.object_com(self.span) - frame.com


@dataclasses.dataclass(frozen=True)
class ObjectVelocity:
    """A passive body's centre-of-mass velocity (x, y)."""

    name: str
    span: Span

    def describe(self) -> str:
        return f"{self.name} COM velocity (2)"

    def width(self, n_points: int) -> int:
        return 2

    def read(self, frame, velocities, carry, width):
        counts = np.full(len(frame.n_points), self.span.count)
        return sensors.com_velocity(frame.object_points(velocities, self.span), counts)


@dataclasses.dataclass(frozen=True)
class ObjectOrientation:
    """A passive body's orientation (one value, radians in [0, 2 pi)), as EvoGym estimates it
    for any object (`sensors.orientation` of its points since the start)."""

    name: str
    span: Span
    needs_origin = True

    def describe(self) -> str:
        return f"{self.name} orientation (1)"

    def width(self, n_points: int) -> int:
        return 1

    def read(self, frame, velocities, carry, width):
        counts = np.full(len(frame.n_points), self.span.count)
        return sensors.orientation(frame.object_points(frame.positions, self.span),
                                   frame.object_points(carry["origin"], self.span), counts)[:, None]


# ---------------------------------------------------------------------- rewards
class _Memoryless:
    """A reward that keeps nothing between steps (its carry entries: none)."""

    def start(self, frame, seeds):
        return {}


@dataclasses.dataclass(frozen=True)
class Advance(_Memoryless):
    """The centre of mass's displacement along `axis` (0: walk right, 1: climb), plus
    `sideways` times the displacement along the other axis (Climber-v2: 0.2)."""

    axis: int = 0
    sideways: float = 0.0

    def describe(self) -> str:
        text = "COM x displacement" if self.axis == 0 else "COM y displacement"
        return text + (f" + {self.sideways} x displacement" if self.sideways else "")

    def __call__(self, before, after, carry):
        reward = after.com[:, self.axis] - before.com[:, self.axis]
        if self.sideways:
            other = 1 - self.axis
            reward = reward + (after.com[:, other] - before.com[:, other]) * self.sideways
        return reward, carry


@dataclasses.dataclass(frozen=True)
class Jump(_Memoryless):
    """Jumper-v0: 10 times the rise minus 5 times the sideways drift of the centre of mass."""

    def describe(self) -> str:
        return "10 x COM rise - 5 x abs(COM x drift)"

    def __call__(self, before, after, carry):
        return ((after.com[:, 1] - before.com[:, 1]) * 10
                - abs(after.com[:, 0] - before.com[:, 0]) * 5), carry


@dataclasses.dataclass(frozen=True)
class Approach(_Memoryless):
    """The Balancers: how much closer the centre of mass came to the cell (x, y) (in voxels),
    summed over the two axes."""

    x: float
    y: float

    def describe(self) -> str:
        return f"approach of the COM to cell ({self.x:g}, {self.y:g}), x plus y"

    def __call__(self, before, after, carry):
        tx, ty = self.x * VOXEL_SIZE, self.y * VOXEL_SIZE
        reward = abs(tx - before.com[:, 0]) - abs(tx - after.com[:, 0])
        reward = reward + (abs(ty - before.com[:, 1]) - abs(ty - after.com[:, 1]))
        return reward, carry


def _below(reward, after_y, before_y, thresh):
    """EvoGym's package tasks: + 10 x the package's drop where it ends below `thresh`."""
    ops = namespace(reward)
    return ops.where(after_y < thresh, reward + 10 * (after_y - before_y), reward)


@dataclasses.dataclass(frozen=True)
class Carry(_Memoryless):
    """Carrier-v0: half the package's and half the robot's advance, plus 10 x the package's
    drop below `thresh` (in voxels)."""

    span: Span
    thresh: float

    def describe(self) -> str:
        return (f"0.5 x (package + robot) x advance + 10 x package drop below y = "
                f"{self.thresh * VOXEL_SIZE:g}")

    def __call__(self, before, after, carry):
        p0, p1 = before.object_com(self.span), after.object_com(self.span)
        reward = (p1[:, 0] - p0[:, 0]) * 0.5
        reward = reward + (after.com[:, 0] - before.com[:, 0]) * 0.5
        return _below(reward, p1[:, 1], p0[:, 1], self.thresh * VOXEL_SIZE), carry


@dataclasses.dataclass(frozen=True)
class Catch(_Memoryless):
    """Catcher-v0: how much closer the robot's and the package's x came, plus 10 x the
    package's drop below `thresh` (in voxels)."""

    span: Span
    thresh: float

    def describe(self) -> str:
        return f"robot-package x gap closed + 10 x package drop below y = {self.thresh * VOXEL_SIZE:g}"

    def __call__(self, before, after, carry):
        p0, p1 = before.object_com(self.span), after.object_com(self.span)
        reward = abs(before.com[:, 0] - p0[:, 0]) - abs(after.com[:, 0] - p1[:, 0])
        return _below(reward, p1[:, 1], p0[:, 1], self.thresh * VOXEL_SIZE), carry


@dataclasses.dataclass(frozen=True)
class CarryToTable(_Memoryless):
    """Carrier-v1: the robot's approach to cell 40 (EvoGym overwrites the package's term), plus
    10 x the package's drop below 6 voxels (4 once the package passed cell 20)."""

    span: Span

    def describe(self) -> str:
        return "robot's approach to x = 4 + 10 x package drop below y = 0.6 (0.4 past x = 2)"

    def __call__(self, before, after, carry):
        ops = namespace(after.com)
        p0, p1 = before.object_com(self.span), after.object_com(self.span)
        goal = 40 * VOXEL_SIZE
        reward = abs(goal - before.com[:, 0]) - abs(goal - after.com[:, 0])
        thresh = ops.where(p1[:, 0] > 20 * VOXEL_SIZE, 4.0 * VOXEL_SIZE, 6.0 * VOXEL_SIZE)
        return _below(reward, p1[:, 1], p0[:, 1], thresh), carry


@dataclasses.dataclass(frozen=True)
class Push(_Memoryless):
    """The Pushers: 0.75 x the package's advance, 0.5 x the robot's, how much closer the two
    came along x, plus 10 x the package's drop below `thresh` (in voxels)."""

    span: Span
    thresh: float = 0.0

    def describe(self) -> str:
        return (f"0.75 x package + 0.5 x robot x advance + closing in x + 10 x package drop "
                f"below y = {self.thresh * VOXEL_SIZE:g}")

    def __call__(self, before, after, carry):
        p0, p1 = before.object_com(self.span), after.object_com(self.span)
        reward = (p1[:, 0] - p0[:, 0]) * 0.75
        reward = reward + (after.com[:, 0] - before.com[:, 0]) * 0.5
        reward = reward + (abs(before.com[:, 0] - p0[:, 0]) - abs(after.com[:, 0] - p1[:, 0]))
        return _below(reward, p1[:, 1], p0[:, 1], self.thresh * VOXEL_SIZE), carry


@dataclasses.dataclass(frozen=True)
class Throw(_Memoryless):
    """Thrower-v0: the package's advance minus a quarter of the robot's (the robot's term
    changes sign where its centre of mass is left of x = 0)."""

    span: Span

    def describe(self) -> str:
        return "package x advance - 0.25 x robot x advance"

    def __call__(self, before, after, carry):
        ops = namespace(after.com)
        p0, p1 = before.object_com(self.span), after.object_com(self.span)
        motion = (before.com[:, 0] - after.com[:, 0]) * 0.25
        motion = ops.where(after.com[:, 0] < 0, -motion, motion)
        return p1[:, 0] - p0[:, 0] + motion, carry


@dataclasses.dataclass(frozen=True)
class MoveBeam(_Memoryless):
    """The beam tasks: how much closer the robot came to the beam along x, plus the beam's
    advance (BeamSlider-v0); BeamToppler-v0 (`topple`) counts its x and 3 x its y movement
    either way, plus 10 x its drop."""

    span: Span
    topple: bool = False

    def describe(self) -> str:
        if self.topple:
            return "closing on the beam in x + abs(beam x move) + 3 x abs(beam y move) + 10 x beam drop"
        return "closing on the beam in x + beam x advance"

    def __call__(self, before, after, carry):
        b0, b1 = before.object_com(self.span), after.object_com(self.span)
        reward = abs(b0[:, 0] - before.com[:, 0]) - abs(b1[:, 0] - after.com[:, 0])
        if self.topple:
            reward = reward + abs(b1[:, 0] - b0[:, 0]) * 1.0
            reward = reward + abs(b1[:, 1] - b0[:, 1]) * 3.0
            reward = reward + (b0[:, 1] - b1[:, 1]) * 10
        else:
            reward = reward + (b1[:, 0] - b0[:, 0]) * 1.0
        return reward, carry


@dataclasses.dataclass(frozen=True)
class Lift(_Memoryless):
    """Lifter-v0: 10 x the package's rise, 10 x its approach to x = 0.55, and 20 x the robot's
    rise where it ends below y = 0.3."""

    span: Span

    def describe(self) -> str:
        return "10 x package rise + 10 x package approach to x = 0.55 + 20 x robot rise below y = 0.3"

    def __call__(self, before, after, carry):
        ops = namespace(after.com)
        p0, p1 = before.object_com(self.span), after.object_com(self.span)
        reward = (p1[:, 1] - p0[:, 1]) * 10
        goal = 5.5 * VOXEL_SIZE
        reward = reward + (abs(goal - p0[:, 0]) - abs(goal - p1[:, 0])) * 10
        low = after.com[:, 1] < 3 * VOXEL_SIZE
        return ops.where(low, reward + 20 * (after.com[:, 1] - before.com[:, 1]), reward), carry


@dataclasses.dataclass(frozen=True)
class Turn:
    """Flipper-v0: the counter-clockwise rotation of the step, counting whole turns (the
    orientation wraps at 2 pi; the carry counts the wraps in "flips")."""

    needs_origin = True

    def describe(self) -> str:
        return "counter-clockwise rotation (whole turns counted)"

    def start(self, frame, seeds):
        return {"flips": np.zeros(len(frame.n_points), np.int64)}

    def __call__(self, before, after, carry):
        ort_1, ort_2 = orientation(before, carry), orientation(after, carry)
        flips = carry["flips"]
        o1, o2 = namespace(ort_1).to_numpy(ort_1), namespace(ort_2).to_numpy(ort_2)
        turned = flips - ((o1 < math.pi / 3) & (o2 > 5 * math.pi / 3))
        turned = turned + ((o1 > 5 * math.pi / 3) & (o2 < math.pi / 3))
        ops = namespace(ort_2)
        before_turns = ops.asarray(flips * 2 * math.pi, ort_1)
        after_turns = ops.asarray(turned * 2 * math.pi, ort_2)
        return (after_turns + ort_2) - (before_turns + ort_1), {**carry, "flips": turned}


@dataclasses.dataclass(frozen=True)
class ShapeArea(_Memoryless):
    """The shape tasks: 10 times the growth (`sign` 1) or shrinkage (-1) of the convex hull."""

    sign: int

    def describe(self) -> str:
        return f"10 x {'growth' if self.sign > 0 else 'shrinkage'} of the convex hull's area"

    def __call__(self, before, after, carry):
        init = sensors.hull_area(before.positions, before.n_points)
        final = sensors.hull_area(after.positions, after.n_points)
        change = (final - init) * 10 if self.sign > 0 else (init - final) * 10
        return _as_output(change, after.com), carry


@dataclasses.dataclass(frozen=True)
class Stretch(_Memoryless):
    """WingspanMazimizer (axis 0) and HeightMaximizer (axis 1): the growth of the extent."""

    axis: int

    def describe(self) -> str:
        return f"growth of the {'width' if self.axis == 0 else 'height'}"

    def __call__(self, before, after, carry):
        final = sensors.span(after.positions, after.n_points, self.axis)
        return final - sensors.span(before.positions, before.n_points, self.axis), carry


def draw_goals(seed: int) -> list[int]:
    """BidirectionalWalker-v0's goal cells for one episode, from its seed: cells drawn from
    GOAL_RANGE until the walk between them from GOAL_FIRST is GOAL_TRAVEL long (EvoGym draws
    them from Python's unseeded global generator)."""
    rng = np.random.default_rng(int(seed))
    goals, position, travel = [], GOAL_FIRST, 0
    while travel < GOAL_TRAVEL:
        goal = int(rng.integers(*GOAL_RANGE))
        travel += abs(position - goal)
        position = goal
        goals.append(goal)
    return goals


@dataclasses.dataclass(frozen=True)
class Goals:
    """BidirectionalWalker-v0: how much closer the centre of mass came to the current goal;
    a goal within 0.2 is done and the next one is scored from the same step. `fixed` replays
    given goal cells (e.g. an EvoGym episode's) instead of drawing them from the seeds."""

    fixed: tuple[int, ...] | None = None

    def describe(self) -> str:
        return "approach of the COM to the current goal (random goals from the seed)"

    def start(self, frame, seeds):
        lists = [list(self.fixed) if self.fixed is not None else draw_goals(s) for s in seeds]
        goals = np.full((len(lists), max(map(len, lists))), -1, np.int64)
        for i, row in enumerate(lists):
            goals[i, :len(row)] = row
        zero = np.zeros(len(lists), np.int64)
        return {"goals": goals, "n_goals": np.array([len(r) for r in lists]), "goal": zero,
                "shown": zero}

    def __call__(self, before, after, carry):
        ops = namespace(after.com)
        goal, n_goals = carry["goal"].copy(), carry["n_goals"]
        reward = ops.zeros(len(goal), after.com)
        scoring = goal < n_goals
        while scoring.any():
            x = np.take_along_axis(carry["goals"], np.minimum(goal, carry["goals"].shape[1] - 1)
                                   [:, None], 1)[:, 0] * VOXEL_SIZE
            x = ops.asarray(x, after.com)
            dist_final = abs(x - after.com[:, 0])
            reward = ops.where(ops.asarray(scoring, reward),
                               abs(x - before.com[:, 0]) - dist_final, reward)
            reached = scoring & ops.to_numpy(dist_final < GOAL_REACHED)
            goal = goal + reached
            scoring = reached & (goal < n_goals)
        return reward, {**carry, "goal": goal, "shown": carry["goal"]}


# ---------------------------------------------------------------------- endings
@dataclasses.dataclass(frozen=True)
class Reach:
    """The episode ends with `bonus` once the centre of mass passes `cells` voxels along
    `axis` (0: x, 1: y)."""

    cells: float
    bonus: float
    axis: int = 0
    name: str = "reached_goal"

    def describe(self) -> str:
        return f"COM {'xy'[self.axis]} > {self.cells * VOXEL_SIZE:.1f}: +{self.bonus:g}"

    def __call__(self, after, carry):
        return self.bonus, after.com[:, self.axis] > self.cells * VOXEL_SIZE


@dataclasses.dataclass(frozen=True)
class ObjectLeftOf:
    """The episode ends with `bonus` once a passive body's centre of mass is left of `cells`
    voxels (the beam tasks: the beam brought to x < 0.2)."""

    object_name: str
    span: Span
    cells: float
    bonus: float
    name: str = "reached_goal"

    def describe(self) -> str:
        return f"{self.object_name} COM x < {self.cells * VOXEL_SIZE:.1f}: +{self.bonus:g}"

    def __call__(self, after, carry):
        return self.bonus, after.object_com(self.span)[:, 0] < self.cells * VOXEL_SIZE


@dataclasses.dataclass(frozen=True)
class Tipped:
    """The episode ends with -`penalty` once the orientation lies strictly between `low` and
    `high` (the robot turned over)."""

    low: float
    high: float
    penalty: float = 3.0
    name: str = "tipped"
    needs_origin = True

    def describe(self) -> str:
        return f"orientation in ({self.low:.2f}, {self.high:.2f}): -{self.penalty:g}"

    def __call__(self, after, carry):
        ort = orientation(after, carry)
        return -self.penalty, (ort > self.low) & (ort < self.high)


@dataclasses.dataclass(frozen=True)
class Below:
    """The episode ends with -`penalty` once the centre of mass is below `y` (fell off), or,
    along x (`axis` 0), left of it."""

    at: float
    penalty: float = 3.0
    axis: int = 1
    name: str = "fell"

    def describe(self) -> str:
        return f"COM {'xy'[self.axis]} < {self.at:g}" + (f": -{self.penalty:g}" if self.penalty else "")

    def __call__(self, after, carry):
        return -self.penalty, after.com[:, self.axis] < self.at


@dataclasses.dataclass(frozen=True)
class AllGoals:
    """BidirectionalWalker-v0: the episode ends with `bonus` once every goal is done."""

    bonus: float = 1.0
    name: str = "reached_goal"

    def describe(self) -> str:
        return f"every goal reached: +{self.bonus:g}"

    def __call__(self, after, carry):
        return self.bonus, carry["goal"] >= carry["n_goals"]
