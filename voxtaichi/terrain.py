"""The world a robot moves in, as data: EvoGym's fixed voxels (ground, steps, holes, walls).

EvoGym builds a world from objects, each a grid of voxels; an object of FIXED voxels never moves
and serves only as contact geometry: robot points inside its voxels, and its corners inside
robot voxels, get EvoGym's penalty contact (the simulator's point/voxel contacts). A
`Terrain` lists such objects; `Terrain.flat()`, Walker-v0's 100 x 1 ground, is the default
everywhere. The simulator loads a terrain's arrays (`Terrain.arrays`) into Taichi ndarrays, as
it loads bodies, so every terrain runs on the same compiled kernels.

Walker-v0's ground is the only terrain compared with EvoGym recordings; on others the contacts
are EvoGym's, summed in this simulator's order (robot surface voxels, then terrain voxels by
column), which EvoGym's box trees may not follow to the last bit.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from voxtaichi.physics import constants as c


@dataclasses.dataclass(frozen=True)
class FixedObject:
    """One EvoGym object of FIXED voxels.

    Attributes:
        col, row: world cell of the grid's bottom-left corner (both >= 0).
        cells: rows of 0/1, top row first (like a body); 4-adjacent voxels of one object are
            connected (the side they share is interior), voxels of different objects are not.
        owner: for the fixed voxels of a scene's soft terrain (a passive body holding fixed
            voxels, `voxtaichi.scene`): that body's object index in the scene; -1 otherwise.
        attached: with an owner, 0/1 rows (the grid's shape) of the owner's movable voxels,
            connected to these: the sides they share are interior.
        corner_points: with an owner, per voxel (row-major) the owner's points (TL, TR, BR,
            BL) at its corners, -1 where a corner is not one of them: contacts of those corners
            act on the owner's points.
    """

    col: int
    row: int
    cells: tuple[tuple[int, ...], ...]
    owner: int = -1
    attached: tuple[tuple[int, ...], ...] | None = None
    corner_points: tuple[tuple[int, int, int, int], ...] | None = None

    def __post_init__(self):
        cells = tuple(tuple(int(bool(v)) for v in r) for r in self.cells)
        object.__setattr__(self, "cells", cells)
        if self.attached is not None:
            object.__setattr__(self, "attached",
                               tuple(tuple(int(bool(v)) for v in r) for r in self.attached))
        if not cells or len({len(r) for r in cells}) != 1 or not any(map(any, cells)):
            raise ValueError("a fixed object needs a rectangular grid with at least one voxel")
        if self.col < 0 or self.row < 0:
            raise ValueError(f"fixed objects lie at cells >= 0, got ({self.col}, {self.row})")

    @classmethod
    def box(cls, col: int, row: int, width: int, height: int) -> "FixedObject":
        """A solid width x height rectangle with its bottom-left cell at (col, row)."""
        return cls(col, row, ((1,) * width,) * height)


@dataclasses.dataclass(frozen=True)
class TerrainArrays:
    """A terrain as the simulator loads it, its voxels sorted by column.

    Attributes:
        corners: float [V, 4, 2] corner positions (TL, TR, BR, BL), EvoGym's expressions
            (0.1 gx + c 0.1, (0.1 gy + H 0.1) - r 0.1) evaluated in the simulator's precision.
        surface: int32 [V, 4] whether each side (top, right, bottom, left) is a surface side.
        columns: int32 [W + 1]: the voxels of world column k are columns[k] .. columns[k+1] - 1.
        bounds: float [4] (min x, min y, max x, max y) of all voxels.
        cells: int32 [V, 2] world cell (col, row) of each voxel.
        owners: int32 [V] the scene object owning each voxel (`FixedObject.owner`; -1: none).
        anchors: int32 [V, 4] the owner's point at each corner (`FixedObject.corner_points`;
            -1: none).
    """

    corners: np.ndarray
    surface: np.ndarray
    columns: np.ndarray
    bounds: np.ndarray
    cells: np.ndarray
    owners: np.ndarray
    anchors: np.ndarray


@dataclasses.dataclass(frozen=True)
class Terrain:
    """The fixed voxels of a world (EvoGym's FIXED objects); see the module docstring."""

    objects: tuple[FixedObject, ...]

    def __post_init__(self):
        object.__setattr__(self, "objects", tuple(self.objects))
        if not self.objects:
            raise ValueError("a terrain needs at least one fixed object")

    @classmethod
    def flat(cls, length: int = c.GROUND_CELLS) -> "Terrain":
        """Walker-v0's ground: `length` x 1 fixed voxels with their bottom-left at cell (0, 0)."""
        return cls((FixedObject.box(0, 0, length, 1),))

    @classmethod
    def from_heights(cls, heights, col: int = 0) -> "Terrain":
        """One object whose column k, from world column `col` on, is heights[k] voxels tall
        (0: a hole down to the plane y = 0): steps, holes and walls in one profile."""
        heights = [int(h) for h in heights]
        top = max(heights)
        return cls((FixedObject(col, 0, tuple(tuple(int(h >= top - r) for h in heights)
                                              for r in range(top))),))

    @functools.cached_property
    def occupancy(self) -> np.ndarray:
        """bool [width, height] over world cells (x, y) from (0, 0): which hold a fixed voxel."""
        cells = np.array([(o.col + k, o.row + len(o.cells) - 1 - r) for o in self.objects
                          for r, row in enumerate(o.cells) for k, v in enumerate(row) if v])
        grid = np.zeros(cells.max(axis=0) + 1, bool)
        grid[cells[:, 0], cells[:, 1]] = True
        return grid

    def plus(self, *objects: FixedObject) -> "Terrain":
        """This terrain with more fixed objects (unconnected to the others)."""
        return Terrain(self.objects + tuple(objects))

    def arrays(self, dtype=np.float64) -> TerrainArrays:
        """The voxels as the simulator loads them, in precision `dtype`."""
        real = np.dtype(dtype).type
        cs = real(c.VOXEL_SIZE)
        corners, surface, cells, owners, anchors = [], [], [], [], []
        for obj in self.objects:
            grid = np.array(obj.cells, dtype=bool)
            n_rows, n_cols = grid.shape
            joined = grid if obj.attached is None else grid | np.array(obj.attached, dtype=bool)
            filled = np.pad(joined, 1)
            y_top = real(obj.row) * cs + real(n_rows) * cs
            owners += [obj.owner] * int(grid.sum())
            anchors += (list(obj.corner_points) if obj.corner_points is not None
                        else [(-1, -1, -1, -1)] * int(grid.sum()))
            for r, k in zip(*np.nonzero(grid)):
                xs = [real(obj.col) * cs + real(k + dc) * cs for dc in (0, 1, 1, 0)]
                ys = [y_top - real(r + dr) * cs for dr in (0, 0, 1, 1)]
                corners.append(np.stack([xs, ys], axis=1))
                # neighbours across top, right, bottom, left (padded grid: cell r, k at r+1, k+1)
                surface.append([not filled[r, k + 1], not filled[r + 1, k + 2],
                                not filled[r + 2, k + 1], not filled[r + 1, k]])
                cells.append((obj.col + k, obj.row + n_rows - 1 - r))
        cells = np.array(cells, dtype=np.int32)
        order = np.argsort(cells[:, 0], kind="stable")
        corners = np.array(corners, dtype=real)[order]
        cells = cells[order]
        columns = np.searchsorted(cells[:, 0], np.arange(cells[:, 0].max() + 2)).astype(np.int32)
        bounds = np.array([corners[:, 0, 0].min(), corners[:, 3, 1].min(),
                           corners[:, 1, 0].max(), corners[:, 0, 1].max()], dtype=real)
        return TerrainArrays(corners, np.array(surface, dtype=np.int32)[order], columns, bounds,
                             cells, np.array(owners, dtype=np.int32)[order],
                             np.array(anchors, dtype=np.int32).reshape(-1, 4)[order])


def world_arrays(terrain, dtype=np.float64) -> TerrainArrays:
    """The arrays a simulator loads for `terrain`: one `Terrain`, or a sequence of them (robots of
    different tasks in one batch), stacked by `stack_worlds`."""
    worlds = (terrain,) if isinstance(terrain, Terrain) else tuple(terrain)
    if not worlds:
        raise ValueError("set_terrain needs a terrain, or a sequence of at least one")
    return stack_worlds([world.arrays(dtype) for world in worlds])


def stack_worlds(worlds: list[TerrainArrays]) -> TerrainArrays:
    """Several terrains' arrays as one simulator loads them, each robot on one of them: voxels
    concatenated world after world, and per world its columns' voxel ranges (int32 [W, C + 1],
    C the widest world's columns; past a world's own columns the ranges are empty) and bounds
    (float [W, 4])."""
    width = max(len(w.columns) for w in worlds)
    offsets = np.cumsum([0] + [len(w.corners) for w in worlds])
    columns = np.stack([np.pad(w.columns, (0, width - len(w.columns)), mode="edge") + offsets[k]
                        for k, w in enumerate(worlds)]).astype(np.int32)
    return TerrainArrays(np.concatenate([w.corners for w in worlds]),
                         np.concatenate([w.surface for w in worlds]), columns,
                         np.stack([w.bounds for w in worlds]),
                         np.concatenate([w.cells for w in worlds]),
                         np.concatenate([w.owners for w in worlds]),
                         np.concatenate([w.anchors for w in worlds]))


FLAT = Terrain.flat()
