"""Scenes: the robot and the passive bodies of a world (EvoGym's boxes, beams, packages, blocks).

EvoGym simulates every object of a world in one set of points and springs: the robot first, then
the passive objects in the order of their names, each a block of its own points (objects never
share a point, even where their corners touch). A scene here is that: one `CompiledBody` whose
voxels carry their object's index (0: the robot), so that the simulator's contact rules can tell
the pairs apart (EvoGym's, `voxtaichi.physics.substep.collide`): a pair of voxels of one object
is processed in both orders (self contacts count twice), a pair of two objects once; only the
robot's own overlaps count for the instability test. Passive bodies have no actuators: their
springs keep their rest lengths. Fixed voxels stay terrain (`voxtaichi.terrain`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from voxtaichi.bodies import (ROBOT_START, CompiledBody, compile_body, compile_grid, first_on_terrain,
                              world_cells)
from voxtaichi.morphology import EMPTY, RIGID, SOFT

if TYPE_CHECKING:
    from voxtaichi.bodies import Bodies


class SceneError(ValueError):
    """A passive body that cannot be simulated, naming it and the problem."""


@dataclass(frozen=True)
class PassiveBody:
    """A movable object of a world: its material grid (row 0 on top; EvoGym's rigid 1 and soft
    2 voxels) with its bottom-left cell at world cell (`col`, `row`)."""

    name: str
    cells: tuple[tuple[int, ...], ...]
    col: int
    row: int

    def __post_init__(self):
        cells = np.asarray(self.cells, dtype=np.int8)
        if cells.ndim != 2 or not (cells != EMPTY).any():
            raise SceneError(f"passive body {self.name!r}: cells must be a non-empty 2-D grid")
        bad = sorted(set(np.unique(cells).tolist()) - {EMPTY, RIGID, SOFT})
        if bad:
            raise SceneError(f"passive body {self.name!r}: materials {bad} are not passive "
                             "(rigid 1 and soft 2 only; fixed voxels are terrain)")
        object.__setattr__(self, "cells", tuple(tuple(int(v) for v in row) for row in cells))
        object.__setattr__(self, "col", int(self.col))
        object.__setattr__(self, "row", int(self.row))

    @property
    def grid(self) -> np.ndarray:
        """int8 [R, C] its material grid."""
        return np.array(self.cells, dtype=np.int8)

    @property
    def occupied(self) -> set[tuple[int, int]]:
        """World cells (x, y) of its voxels."""
        return set(world_cells(self.grid, (self.col, self.row)))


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
        parts.append(compile_grid(obj.grid, (obj.col, obj.row)))
    return concatenate(parts)


def concatenate(parts: list[CompiledBody]) -> CompiledBody:
    """One compiled body of `parts` (the first is the robot): indices offset part by part,
    the passive parts' actuators dropped."""
    robot = parts[0]
    points = springs = 0
    ends, corners, sides, objects, actuators = [], [], [], [], []
    for k, part in enumerate(parts):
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
        robot_points=robot.n_points, robot_springs=robot.n_springs)


def spans(objects) -> dict:
    """{name: `voxtaichi.tasks.base.Span`} of each passive body of a scene: where its points lie
    after the robot's, in EvoGym's order."""
    from voxtaichi.tasks.base import Span

    out, offset = {}, 0
    for obj in scene_order(objects):
        count = compile_grid(obj.grid, (obj.col, obj.row)).n_points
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


def compile_for_task(bodies, task, min_actuators: int | None = None) -> Bodies:
    """The batch a task simulates: each body alone at the task's start cell, or, where the
    task's world holds passive bodies, each body's scene with them.

    Raises:
        InvalidBodyError or SceneError: naming the first body that cannot start (invalid, on
            the terrain, or on a passive body).
    """
    from voxtaichi.bodies import check_start_clear, compile_bodies
    from voxtaichi.morphology import InvalidBodyError

    passive = getattr(task, "passive", ())
    check_on_terrain(passive, task.terrain)
    if not passive:
        batch = compile_bodies(bodies, min_actuators=min_actuators, start=task.start_cell)
    else:
        scenes = []
        for i, body in enumerate(bodies):
            try:
                scenes.append(compile_scene(body, passive, start=task.start_cell,
                                            min_actuators=min_actuators))
            except (InvalidBodyError, SceneError) as err:
                raise type(err)(f"body {i}: {err}") from None
        batch = compile_bodies(scenes)
    check_start_clear(batch, task.terrain, task.start_cell)
    return batch
