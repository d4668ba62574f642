"""Scenes: the robot and the passive bodies of a world (EvoGym's boxes, beams, packages, blocks).

EvoGym simulates every object of a world in one set of points and springs: the robot first, then
the passive objects in the order of their names, each a block of its own points (objects never
share a point, even where their corners touch). A scene here is that: one `CompiledBody` whose
voxels carry their object's index (0: the robot), so that the simulator's contact rules can tell
the pairs apart (EvoGym's, `voxtaichi.physics.substep.collide`): a pair of voxels of one object
is processed in both orders (self contacts count twice), a pair of two objects once; only the
robot's own overlaps count for the instability test. Passive bodies have no actuators: their
springs keep their rest lengths. Fixed voxels stay terrain (`voxtaichi.terrain`).

Soft terrain (EvoGym's bridges, a cave's soft ceiling, a pipe's soft walls) is one object that
mixes fixed and movable voxels. Here it is a passive body holding FIXED voxels: its fixed voxels
become terrain owned by it (`soft_terrain`), its movable voxels a passive body whose points on
the fixed voxels are fixed points (EvoGym's rule: the integrator's update and the length clamp
leave them alone). Only their stage states move, so they keep the forces EvoGym gives them:
their springs, gravity, drag and contacts, including those of the owned terrain's corners and
sides, which are theirs (`FixedObject.corner_points`). The fixed voxels' own springs join
fixed points only and are left out (their forces are round-off: their lengths never change).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from voxtaichi.bodies import (ROBOT_START, CompiledBody, compile_body, compile_grid, first_on_terrain,
                              world_cells)
from voxtaichi.morphology import EMPTY, FIXED, RIGID, SOFT
from voxtaichi.terrain import FixedObject

if TYPE_CHECKING:
    from voxtaichi.bodies import Bodies


class SceneError(ValueError):
    """A passive body that cannot be simulated, naming it and the problem."""


@dataclass(frozen=True)
class PassiveBody:
    """A movable object of a world: its material grid (row 0 on top; EvoGym's rigid 1 and soft
    2 voxels, and fixed 5 voxels holding them in place: soft terrain) with its bottom-left cell
    at world cell (`col`, `row`)."""

    name: str
    cells: tuple[tuple[int, ...], ...]
    col: int
    row: int

    def __post_init__(self):
        cells = np.asarray(self.cells, dtype=np.int8)
        if cells.ndim != 2 or not (cells != EMPTY).any():
            raise SceneError(f"passive body {self.name!r}: cells must be a non-empty 2-D grid")
        bad = sorted(set(np.unique(cells).tolist()) - {EMPTY, RIGID, SOFT, FIXED})
        if bad:
            raise SceneError(f"passive body {self.name!r}: materials {bad} are not passive "
                             "(rigid 1, soft 2 and fixed 5 only)")
        fixed = np.pad(cells == FIXED, 1)
        rigid = np.argwhere(cells == RIGID)
        if any(fixed[r:r + 3, c:c + 3].any() for r, c in rigid):
            raise SceneError(f"passive body {self.name!r}: a rigid voxel touches a fixed one, "
                             "which is not simulated (the rigid length clamp would move fixed points)")
        object.__setattr__(self, "cells", tuple(tuple(int(v) for v in row) for row in cells))
        object.__setattr__(self, "col", int(self.col))
        object.__setattr__(self, "row", int(self.row))

    @property
    def grid(self) -> np.ndarray:
        """int8 [R, C] its material grid."""
        return np.array(self.cells, dtype=np.int8)

    @property
    def anchored(self) -> bool:
        """Whether fixed voxels hold its movable ones (soft terrain)."""
        grid = self.grid
        return bool((grid == FIXED).any() and np.isin(grid, (RIGID, SOFT)).any())

    @property
    def held(self) -> bool:
        """Whether all its voxels are fixed: an immovable object placed per episode (Catcher's
        pegs), simulated with the robot as its own object of fixed points."""
        grid = self.grid
        return not np.isin(grid, (RIGID, SOFT)).any()

    @property
    def simulated(self) -> np.ndarray:
        """int8 [R, C] the voxels the scene simulates: all of them, but for soft terrain its
        movable ones (its fixed voxels are terrain, `soft_terrain`)."""
        grid = self.grid
        return np.where(grid == FIXED, EMPTY, grid).astype(np.int8) if self.anchored else grid

    @property
    def occupied(self) -> set[tuple[int, int]]:
        """World cells (x, y) of the voxels the scene simulates."""
        return set(world_cells(self.simulated, (self.col, self.row)))

    def moved(self, dx: int, dy: int) -> "PassiveBody":
        """This body placed (dx, dy) cells further."""
        return replace(self, col=self.col + dx, row=self.row + dy)

    def compiled(self) -> tuple[CompiledBody, np.ndarray]:
        """Its movable voxels compiled as EvoGym builds the whole object (points shared with the
        fixed voxels included), and int32 [F, 4] the points (-1: none) at the corners of its
        fixed voxels, row-major; the compiled body's `fixed_points` are those on fixed voxels.
        Compiled once per body (every robot's scene of a batch shares it; read only)."""
        return self._compiled

    @cached_property
    def _compiled(self) -> tuple[CompiledBody, np.ndarray]:
        grid = self.grid
        whole = compile_grid(np.where(grid == FIXED, RIGID, grid).astype(np.int8),
                             (self.col, self.row))
        fixed = np.array([grid[tuple(cell)] == FIXED for cell in whole.voxel_cells], dtype=bool)
        if self.held:        # fixed voxels: never clamped as rigid ones are, every point fixed
            return (replace(whole, voxel_rigid=np.zeros_like(whole.voxel_rigid),
                            fixed_points=np.arange(whole.n_points, dtype=np.int32)),
                    np.zeros((0, 4), np.int32))
        if not fixed.any():
            return whole, np.zeros((0, 4), np.int32)
        return _without_fixed_voxels(whole, fixed)


def _without_fixed_voxels(whole: CompiledBody, fixed: np.ndarray) -> tuple[CompiledBody, np.ndarray]:
    """`whole` without its `fixed` voxels: the points and springs of its other voxels (EvoGym's
    order kept), and the new index of each fixed voxel's corners (-1: not kept)."""
    keep_voxels = ~fixed
    keep_points = np.zeros(whole.n_points, bool)
    keep_points[whole.voxel_corners[keep_voxels].ravel()] = True
    new_point = np.cumsum(keep_points) - 1
    new_point[~keep_points] = -1
    diagonals = 2 * np.arange(whole.n_voxels)     # the two diagonals of each voxel, voxel by voxel
    n_sides = whole.n_springs - 2 * whole.n_voxels
    keep_springs = np.zeros(whole.n_springs, bool)
    keep_springs[whole.voxel_sides[keep_voxels].ravel()] = True
    keep_springs[n_sides + diagonals[keep_voxels]] = True
    keep_springs[n_sides + diagonals[keep_voxels] + 1] = True
    new_spring = np.cumsum(keep_springs) - 1
    on_fixed = np.zeros(whole.n_points, bool)
    on_fixed[whole.voxel_corners[fixed].ravel()] = True
    part = replace(
        whole, positions=whole.positions[keep_points],
        spring_ends=new_point[whole.spring_ends[keep_springs]].astype(np.int32),
        rest_lengths=whole.rest_lengths[keep_springs], stiffness=whole.stiffness[keep_springs],
        voxel_corners=new_point[whole.voxel_corners[keep_voxels]].astype(np.int32),
        voxel_sides=new_spring[whole.voxel_sides[keep_voxels]].astype(np.int32),
        voxel_surface=whole.voxel_surface[keep_voxels], voxel_cells=whole.voxel_cells[keep_voxels],
        voxel_rigid=whole.voxel_rigid[keep_voxels],
        actuator_voxels=np.zeros(0, np.int32),
        spring_actuators=np.full((int(keep_springs.sum()), 2), -1, np.int32),
        fixed_points=new_point[on_fixed & keep_points].astype(np.int32))
    return part, new_point[whole.voxel_corners[fixed]].astype(np.int32)


def soft_terrain(objects) -> tuple[FixedObject, ...]:
    """The fixed voxels of the scene's anchored passive bodies (soft terrain) as terrain owned
    by them: the fixed objects a task's terrain holds besides its own (`scene_task_world`)."""
    out = []
    for k, obj in enumerate(scene_order(objects), start=1):
        if obj.anchored:
            _part, corners = obj.compiled()
            grid = obj.grid
            out.append(FixedObject(obj.col, obj.row, tuple(map(tuple, (grid == FIXED).astype(int))),
                                   owner=k, attached=tuple(map(tuple, np.isin(grid, (RIGID, SOFT)).astype(int))),
                                   corner_points=tuple(map(tuple, corners.tolist()))))
    if len(out) > 1:
        raise SceneError("a scene holds at most one passive body with fixed voxels (soft terrain)")
    return tuple(out)


def scene_order(objects) -> list[PassiveBody]:
    """EvoGym's order of a world's passive bodies: by name (Python's string order)."""
    return sorted(objects, key=lambda o: o.name)


def compile_scene(robot, objects, start: tuple[int, int] = ROBOT_START,
                  min_actuators: int | None = None) -> CompiledBody:
    """The robot `robot` (a material grid, validated as `compile_body` does) at `start` and the
    passive bodies `objects` (`PassiveBody`, taken in EvoGym's order, `scene_order`) as one
    compiled body: points, springs and voxels of each object in turn, the robot first.

    Raises:
        InvalidBodyError: an invalid robot. SceneError: a passive body overlapping the robot or
            another one.
    """
    parts = [compile_body(robot, min_actuators=min_actuators, start=start)]
    taken = {cell: "the robot" for cell in world_cells(parts[0].body, start)}
    for obj in scene_order(objects):
        for cell in sorted(obj.occupied):
            if cell in taken:
                raise SceneError(f"passive body {obj.name!r} overlaps {taken[cell]} at world cell "
                                 f"{cell}")
            taken[cell] = f"passive body {obj.name!r}"
        parts.append(obj.compiled()[0])
    anchored = [k for k, obj in enumerate(scene_order(objects), start=1) if obj.anchored]
    return concatenate(parts, anchored[0] if anchored else -1)


def concatenate(parts: list[CompiledBody], anchored: int = -1) -> CompiledBody:
    """One compiled body of `parts` (the first is the robot): indices offset part by part,
    the passive parts' actuators dropped; part `anchored` (if any) is soft terrain, whose
    terrain's `corner_points` count from its first point."""
    robot = parts[0]
    points = springs = 0
    ends, corners, sides, objects, actuators, fixed = [], [], [], [], [], []
    anchor_base = -1
    for k, part in enumerate(parts):
        if part.fixed_points is not None and len(part.fixed_points):
            fixed.append(part.fixed_points + points)
        if k == anchored:
            anchor_base = points
        ends.append(part.spring_ends + points)
        corners.append(part.voxel_corners + points)
        sides.append(part.voxel_sides + springs)
        objects.append(np.full(part.n_voxels, k, np.int32))
        actuators.append(part.spring_actuators if k == 0 else np.full_like(part.spring_actuators, -1))
        points, springs = points + part.n_points, springs + part.n_springs
    return replace(
        robot,
        positions=np.concatenate([p.positions for p in parts]),
        spring_ends=np.concatenate(ends), rest_lengths=np.concatenate([p.rest_lengths for p in parts]),
        stiffness=np.concatenate([p.stiffness for p in parts]),
        voxel_corners=np.concatenate(corners), voxel_sides=np.concatenate(sides),
        voxel_surface=np.concatenate([p.voxel_surface for p in parts]),
        voxel_cells=np.concatenate([p.voxel_cells for p in parts]),
        voxel_rigid=np.concatenate([p.voxel_rigid for p in parts]),
        spring_actuators=np.concatenate(actuators), voxel_objects=np.concatenate(objects),
        robot_points=robot.n_points, robot_springs=robot.n_springs,
        fixed_points=np.concatenate(fixed) if fixed else None, anchor_base=anchor_base)


def spans(objects) -> dict:
    """{name: `voxtaichi.tasks.base.Span`} of each passive body of a scene: where its points lie
    after the robot's, in EvoGym's order."""
    from voxtaichi.tasks.base import Span

    out, offset = {}, 0
    for obj in scene_order(objects):
        count = obj.compiled()[0].n_points
        out[obj.name], offset = Span(offset, count), offset + count
    return out


def check_on_terrain(objects, terrain) -> None:
    """Refuses passive bodies that start inside the terrain's fixed voxels (EvoGym would push
    them out with huge contact forces).

    Raises:
        SceneError: naming the body and the world cell.
    """
    if not objects:
        return
    occupied = terrain.occupancy
    for obj in scene_order(objects):
        hit = first_on_terrain(sorted(obj.occupied), occupied)
        if hit is not None:
            raise SceneError(f"passive body {obj.name!r} overlaps the terrain at world cell "
                             f"{hit}, which holds a fixed voxel")


def compile_for_task(bodies, task, min_actuators: int | None = None, seeds=None) -> Bodies:
    """The batch a task simulates: each body alone at the task's start cell, or, where the
    task's world holds passive bodies, each body's scene with them (where the task places them
    per episode, as its episode's seed says: `seeds` int [N], default 0 each).

    Raises:
        InvalidBodyError or SceneError: naming the first body that cannot start (invalid, on
            the terrain, or on a passive body).
    """
    from voxtaichi.bodies import check_start_clear, compile_bodies
    from voxtaichi.morphology import InvalidBodyError

    passive = getattr(task, "passive", ())
    if not passive:
        batch = compile_bodies(bodies, min_actuators=min_actuators, start=task.start_cell)
    else:
        seeds = np.zeros(len(bodies), np.int64) if seeds is None else np.asarray(seeds)
        worlds = {int(seed): task.passive_for(seed) for seed in np.unique(seeds)}
        for world in worlds.values():
            check_on_terrain(world, task.terrain)
        scenes = []
        for i, body in enumerate(bodies):
            try:
                scenes.append(compile_scene(body, worlds[int(seeds[i])], start=task.start_cell,
                                            min_actuators=min_actuators))
            except (InvalidBodyError, SceneError) as err:
                raise type(err)(f"body {i}: {err}") from None
        batch = compile_bodies(scenes)
    check_start_clear(batch, task.terrain, task.start_cell)
    return batch
