"""EvoGym's worlds of fixed voxels as data: its world-file format read by a reader of our own,
and the worlds and robot start cells of its 19 fixed-world tasks.

An EvoGym world file (``evogym/envs/sim_files/*.json``) holds ``grid_width``, ``grid_height`` and
named objects, each a list of flat cell ``indices`` (x + y * grid_width, y = 0 the bottom row),
their voxel ``types`` (5: FIXED) and their ``neighbors`` (which voxels are connected). EvoGym
places an object by its bounding box (its lowest x and y), and computes its voxels' corners from
that box, so ``FixedObject`` keeps the same box: the corners then follow EvoGym's expressions.

``fixed_worlds.json`` (package data, written by ``benchmarks/derive_worlds.py`` from EvoGym
2.0.0's source) names, for every task whose world is fixed voxels and the robot alone, its
world and the cell of the robot's bottom-left voxel; ``task_world(name)`` gives both.
"""

from __future__ import annotations

import functools
import json
from importlib import resources
from pathlib import Path

import numpy as np

from voxtaichi.morphology import FIXED
from voxtaichi.scene import PassiveBody, SceneError
from voxtaichi.terrain import FixedObject, Terrain

EVOGYM_TYPE_NAMES = {0: "empty", 1: "rigid", 2: "soft", 3: "horizontal actuator",
                     4: "vertical actuator", 5: "fixed"}


class WorldFileError(ValueError):
    """A world file that cannot be read as fixed voxels, naming the file and the problem."""


def read_evogym_world(source) -> tuple[int, int, dict[str, FixedObject]]:
    """An EvoGym world file (a path, or its parsed JSON) of fixed voxels only, as (width,
    height, {name: FixedObject}).

    Raises:
        WorldFileError: on a malformed file, an object with voxels that are not fixed (boxes,
            soft terrain: worlds with other bodies, `read_evogym_scene`), cells outside the
            grid, or 4-adjacent voxels of one object that are not connected (the terrain model
            connects them).
    """
    width, height, fixed, passive = read_evogym_scene(source)
    if passive:
        name, body = next(iter(passive.items()))
        kinds = sorted({EVOGYM_TYPE_NAMES[int(t)] for t in np.unique(body.cells) if t})
        raise WorldFileError(f"{_where(source)}: object {name!r} has {', '.join(kinds)} voxels; "
                             "only worlds of fixed voxels are terrain (worlds with other bodies are not)")
    return width, height, fixed


def read_evogym_scene(source) -> tuple[int, int, dict[str, FixedObject], dict[str, PassiveBody]]:
    """An EvoGym world file (a path, or its parsed JSON) as (width, height, its objects of
    fixed voxels, its passive bodies of rigid and soft voxels), each in the file's order. An
    object mixing fixed and movable voxels (soft terrain) is a passive body holding fixed
    voxels (`voxtaichi.scene`).

    Raises:
        WorldFileError: on a malformed file, cells outside the grid, 4-adjacent voxels of one
            object that are not connected (both models connect them), or soft terrain that
            is not simulated (a rigid voxel touching a fixed one).
    """
    where = _where(source)
    try:
        data = source if isinstance(source, dict) else json.loads(Path(source).read_text())
        width, height, objects = int(data["grid_width"]), int(data["grid_height"]), data["objects"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise WorldFileError(f"{where}: not an EvoGym world file ({type(err).__name__}: {err})") from None
    fixed, passive = {}, {}
    for name, obj in objects.items():
        x0, y0, grid = _object_grid(where, name, obj, width, height)
        kinds = set(np.unique(grid).tolist()) - {0}
        if kinds == {FIXED}:
            fixed[name] = FixedObject(x0, y0, tuple(tuple(int(v == FIXED) for v in row) for row in grid))
        else:
            try:
                passive[name] = PassiveBody(name, grid, x0, y0)
            except SceneError as err:
                raise WorldFileError(f"{where}: {err}") from None
    if not fixed and not passive:
        raise WorldFileError(f"{where}: the world has no objects")
    return width, height, fixed, passive


def _where(source) -> str:
    return str(source) if not isinstance(source, dict) else "world"


def _object_grid(where: str, name: str, obj: dict, width: int, height: int):
    """(x0, y0, int grid of EvoGym voxel types, top row first) of one object."""
    try:
        indices = [int(i) for i in obj["indices"]]
        types = [int(t) for t in obj["types"]]
        neighbors = {int(k): {int(n) for n in v} for k, v in obj["neighbors"].items()}
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise WorldFileError(f"{where}: object {name!r} is malformed ({type(err).__name__})") from None
    if not indices or len(indices) != len(types) or set(neighbors) != set(indices):
        raise WorldFileError(f"{where}: object {name!r} has {len(indices)} indices, {len(types)} "
                             f"types and {len(neighbors)} neighbour lists")
    unknown = sorted({t for t in types if t not in EVOGYM_TYPE_NAMES or t == 0})
    if unknown:
        raise WorldFileError(f"{where}: object {name!r} has voxels of unknown type {unknown}")
    if min(indices) < 0 or max(indices) >= width * height:
        raise WorldFileError(f"{where}: object {name!r} has cells outside the {width} x {height} grid")
    cells = {(i % width, i // width): t for i, t in zip(indices, types)}
    for i in indices:
        x, y = i % width, i // width
        for dx, dy in ((1, 0), (0, 1)):
            j = (y + dy) * width + x + dx
            if (x + dx, y + dy) in cells and (j not in neighbors[i] or i not in neighbors[j]):
                raise WorldFileError(f"{where}: object {name!r}: voxels at ({x}, {y}) and "
                                     f"({x + dx}, {y + dy}) touch but are not connected")
    x0, y0 = min(x for x, _ in cells), min(y for _, y in cells)
    x1, y1 = max(x for x, _ in cells), max(y for _, y in cells)
    grid = np.array([[cells.get((x, y), 0) for x in range(x0, x1 + 1)] for y in range(y1, y0 - 1, -1)],
                    dtype=np.int8)
    return x0, y0, grid


@functools.cache
def _catalogue() -> dict:
    return json.loads(resources.files("voxtaichi").joinpath("data/fixed_worlds.json").read_text())


def fixed_world_tasks() -> tuple[str, ...]:
    """EvoGym's tasks whose world is fixed voxels and the robot alone, in EvoGym's order."""
    return tuple(_catalogue()["tasks"])


def task_world(task: str) -> tuple[Terrain, tuple[int, int]]:
    """The terrain of ``task``'s world and the cell (x, y) of the robot's bottom-left voxel.

    Raises:
        ValueError: for a task that is not one of ``fixed_world_tasks()`` (naming them).
    """
    catalogue = _catalogue()
    if task not in catalogue["tasks"]:
        raise ValueError(f"unknown fixed-world task {task!r}; choose one of "
                         f"{', '.join(catalogue['tasks'])}")
    entry = catalogue["tasks"][task]
    return world_terrain(entry["world"]), (int(entry["start"][0]), int(entry["start"][1]))


def world_objects(world: str) -> dict[str, FixedObject]:
    """The named objects of one of the catalogue's worlds, by its EvoGym file name (e.g.
    "ShapeChange", the world of the four shape tasks), in the file's order."""
    worlds = _catalogue()["worlds"]
    if world not in worlds:
        raise ValueError(f"unknown world {world!r}; choose one of {', '.join(worlds)}")
    return {name: FixedObject(o["col"], o["row"], tuple(tuple(int(v) for v in row) for row in o["cells"]))
            for name, o in worlds[world]["objects"].items()}


def world_terrain(world: str) -> Terrain:
    """The terrain of one of the catalogue's worlds (all its objects), by its EvoGym file name."""
    return Terrain(tuple(world_objects(world).values()))


def world_entry(width: int, height: int, objects: dict[str, FixedObject],
                bodies: dict[str, PassiveBody] | None = None) -> dict:
    """A world as ``fixed_worlds.json`` stores it (cells as strings of 0/1, top row first);
    passive bodies, if any, under "bodies" (cells as strings of their materials)."""
    entry = {"width": width, "height": height,
             "objects": {name: {"col": o.col, "row": o.row,
                                "cells": ["".join(map(str, row)) for row in o.cells]}
                         for name, o in objects.items()}}
    if bodies:
        entry["bodies"] = {name: {"col": b.col, "row": b.row,
                                  "cells": ["".join(map(str, row)) for row in b.cells]}
                           for name, b in bodies.items()}
    return entry


@functools.cache
def _scene_catalogue() -> dict:
    return json.loads(resources.files("voxtaichi").joinpath("data/scene_worlds.json").read_text())


def scene_world_tasks() -> tuple[str, ...]:
    """EvoGym's tasks whose world file holds passive bodies besides fixed voxels, in EvoGym's
    order (Catcher's and Traverser's constructors add theirs: not among them)."""
    return tuple(_scene_catalogue()["tasks"])


def scene_task_offsets(task: str) -> tuple[tuple[int, int], tuple[int, int]] | None:
    """The inclusive ranges ((x lo, x hi), (y lo, y hi)) of the offsets at which one of
    ``scene_world_tasks()`` places its passive bodies each episode (Catcher-v0's), or None."""
    offsets = _scene_catalogue()["tasks"][task].get("offsets")
    return None if offsets is None else (tuple(offsets["x"]), tuple(offsets["y"]))


def scene_task_world(task: str) -> tuple[Terrain, tuple[int, int], tuple[PassiveBody, ...]]:
    """The terrain, the robot's start cell and the passive bodies (in EvoGym's order) of one of
    ``scene_world_tasks()``.

    Raises:
        ValueError: for another task (naming them).
    """
    from voxtaichi.scene import scene_order

    catalogue = _scene_catalogue()
    if task not in catalogue["tasks"]:
        raise ValueError(f"unknown task with passive bodies {task!r}; choose one of "
                         f"{', '.join(catalogue['tasks'])}")
    entry = catalogue["tasks"][task]
    world = catalogue["worlds"][entry["world"]]
    from voxtaichi.scene import soft_terrain

    bodies = scene_order(PassiveBody(name, np.array([[int(v) for v in row] for row in b["cells"]]),
                                     b["col"], b["row"]) for name, b in world["bodies"].items())
    terrain = Terrain(tuple(FixedObject(o["col"], o["row"], tuple(tuple(int(v) for v in row) for row in o["cells"]))
                            for o in world["objects"].values()) + soft_terrain(bodies))
    return terrain, (int(entry["start"][0]), int(entry["start"][1])), tuple(bodies)
