"""Compile voxel bodies into EvoGym's point-mass/spring model, padded into one batch.

This is the simulator's static "system" (brax's `System`): per robot the points, springs,
voxels, surface sides and actuators, in exactly EvoGym's creation order, so that point indices,
action order and the initial positions match EvoGym's bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from voxtaichi.morphology import H_ACT, RIGID, SOFT, V_ACT, validate_body
from voxtaichi.physics import constants as c

# Corner order of a voxel (TL, TR, BR, BL) and side order (top, right, bottom, left), as EvoGym.
TL, TR, BR, BL = range(4)
TOP, RIGHT, BOTTOM, LEFT = range(4)


@dataclass(frozen=True)
class CompiledBody:
    """One robot in EvoGym's representation (arrays indexed in EvoGym's order).

    Attributes:
        body: int8 [R, C] material grid, row 0 on top.
        positions: float64 [P, 2] initial point positions.
        spring_ends: int32 [S, 2] endpoints (a, b); surface bottom/left sides are re-oriented
            so that every surface side rotated by +90 degrees points outward.
        rest_lengths: float64 [S]; stiffness: float64 [S].
        voxel_corners: int32 [V, 4] point indices (TL, TR, BR, BL) of non-empty cells, row-major.
        voxel_sides: int32 [V, 4] spring indices (top, right, bottom, left).
        voxel_surface: bool [V, 4] whether each side lies on the surface.
        voxel_cells: int32 [V, 2] (row, col) of each voxel.
        voxel_rigid: bool [V].
        actuator_voxels: int32 [A] voxel indices of actuators (row-major = action order).
        spring_actuators: int32 [S, 2] actuator indices driving each spring (-1 for none).
        voxel_objects: int32 [V] the object each voxel belongs to: 0 the robot, k >= 1 the
            scene's k-th passive body (`voxtaichi.scene`); None: the robot alone.
        robot_points, robot_springs: the robot's points and springs, the first ones (None: all).
        fixed_points: int32 [F] points that never move (a scene's soft terrain, on its fixed
            voxels); None: none.
        anchor_base: where the points of the scene's soft terrain start (its terrain's
            `corner_points` count from there); -1: no soft terrain.
    """

    body: np.ndarray
    positions: np.ndarray
    spring_ends: np.ndarray
    rest_lengths: np.ndarray
    stiffness: np.ndarray
    voxel_corners: np.ndarray
    voxel_sides: np.ndarray
    voxel_surface: np.ndarray
    voxel_cells: np.ndarray
    voxel_rigid: np.ndarray
    actuator_voxels: np.ndarray
    spring_actuators: np.ndarray
    voxel_objects: np.ndarray | None = None
    robot_points: int | None = None
    robot_springs: int | None = None
    fixed_points: np.ndarray | None = None
    anchor_base: int = -1

    @property
    def n_points(self) -> int:
        return len(self.positions)

    @property
    def n_robot_points(self) -> int:
        return self.n_points if self.robot_points is None else self.robot_points

    @property
    def passive_sizes(self) -> tuple[int, int, int]:
        """(points, springs, voxels) of a scene's passive bodies (zeros for a robot alone)."""
        if self.voxel_objects is None:
            return 0, 0, 0
        return (self.n_points - self.robot_points, self.n_springs - self.robot_springs,
                int((self.voxel_objects != 0).sum()))

    @property
    def objects(self) -> np.ndarray:
        """int32 [V]: each voxel's object (0: the robot)."""
        return np.zeros(self.n_voxels, np.int32) if self.voxel_objects is None else self.voxel_objects

    @property
    def n_springs(self) -> int:
        return len(self.rest_lengths)

    @property
    def n_voxels(self) -> int:
        return len(self.voxel_corners)

    @property
    def n_actuators(self) -> int:
        return len(self.actuator_voxels)

    @property
    def surface_voxels(self) -> np.ndarray:
        return np.flatnonzero(self.voxel_surface.any(axis=1)).astype(np.int32)

    @property
    def rigid_sides(self) -> np.ndarray:
        """Spring indices of rigid voxels' sides, row-major, each voxel top/right/bottom/left."""
        return self.voxel_sides[self.voxel_rigid].reshape(-1).astype(np.int32)


ROBOT_START = (c.ROBOT_CELL_X, c.ROBOT_CELL_Y)  # Walker-v0's: the robot's bottom-left cell


@dataclass(frozen=True)
class _Topology:
    """A grid's points and springs before placement: EvoGym's creation order, points as lattice
    corners (column, row counted from the top), springs as [a, b, rest length, stiffness]."""

    grid: np.ndarray
    lattice: list            # (col, row) of each point
    springs: list            # [a, b, rest, k], side springs then the two diagonals per voxel
    corner: dict             # (r, col) -> [tl, tr, br, bl] point indices
    side: dict               # (r, col) -> [top, right, bottom, left] spring indices
    cells: list              # (r, col) of each voxel, row-major
    surface: np.ndarray      # bool [V, 4]


def compile_body(body, min_actuators: int | None = None, start: tuple[int, int] = ROBOT_START) -> CompiledBody:
    """Build EvoGym's points and springs for `body` with its bottom-left cell at `start`.

    Args:
        body: int [R, C] material grid (row 0 on top).
        min_actuators: viability threshold passed to validation.
        start: the world cell (x, y) of the body's bottom-left voxel (Walker-v0's (1, 1) by
            default; a task's start cell).

    Raises:
        InvalidBodyError: the body breaks a viability rule.
    """
    return compile_grid(validate_body(body, min_actuators=min_actuators), start)


def compile_grid(grid: np.ndarray, start: tuple[int, int]) -> CompiledBody:
    """`compile_body` of a material grid taken as it is (a passive body of a scene, which
    the robot's viability rules do not concern)."""
    topology = _share_corners_and_sides(grid)
    _add_materials(topology)
    _orient_surface(topology)
    springs = np.array(topology.springs, dtype=object)
    cells = topology.cells
    actuators = [v for v, cell in enumerate(cells) if grid[cell] in (H_ACT, V_ACT)]
    return CompiledBody(
        body=grid,
        positions=_place(topology, start),
        spring_ends=springs[:, :2].astype(np.int32),
        rest_lengths=springs[:, 2].astype(np.float64),
        stiffness=springs[:, 3].astype(np.float64),
        voxel_corners=np.array([topology.corner[cell] for cell in cells], dtype=np.int32),
        voxel_sides=np.array([topology.side[cell] for cell in cells], dtype=np.int32),
        voxel_surface=topology.surface,
        voxel_cells=np.array(cells, dtype=np.int32).reshape(-1, 2),
        voxel_rigid=np.array([grid[cell] == RIGID for cell in cells], dtype=bool),
        actuator_voxels=np.array(actuators, dtype=np.int32),
        spring_actuators=_actuated_springs(topology, actuators),
    )


def _share_corners_and_sides(grid: np.ndarray) -> _Topology:
    """Points and side springs in EvoGym's order: voxels row-major, each sharing the corners
    and sides of the connected neighbours above and to its left (diagonal neighbours share a
    corner only through a connected orthogonal one)."""
    n_rows, n_cols = grid.shape
    filled = grid != 0

    def linked(r, col, dr, dc):
        rr, cc = r + dr, col + dc
        return 0 <= rr < n_rows and 0 <= cc < n_cols and filled[r, col] and filled[rr, cc]

    lattice, springs, corner, side = [], [], {}, {}

    def new_point(r, col):
        lattice.append((col, r))
        return len(lattice) - 1

    def new_spring(a, b):
        springs.append([a, b, abs(c.VOXEL_SIZE), c.K_RIGID_SIDE])
        return len(springs) - 1

    cells = [(r, col) for r in range(n_rows) for col in range(n_cols) if filled[r, col]]
    for r, col in cells:
        up, left = linked(r, col, -1, 0), linked(r, col, 0, -1)
        right = linked(r, col, 0, 1)
        up_left = (up and linked(r - 1, col, 0, -1)) or (left and linked(r, col - 1, -1, 0))
        up_right = (up and linked(r - 1, col, 0, 1)) or (right and linked(r, col + 1, -1, 0))
        tl = tr = None
        if up:
            tl, tr = corner[r - 1, col][BL], corner[r - 1, col][BR]
        if left:
            tl = corner[r, col - 1][TR]
        if up_left:
            tl = corner[r - 1, col - 1][BR]
        if up_right:
            tr = corner[r - 1, col + 1][BL]
        tl = new_point(r, col) if tl is None else tl
        tr = new_point(r, col + 1) if tr is None else tr
        bl = corner[r, col - 1][BR] if left else new_point(r + 1, col)
        br = new_point(r + 1, col + 1)
        corner[r, col] = [tl, tr, br, bl]
        top = side[r - 1, col][BOTTOM] if up else new_spring(tl, tr)
        bottom = new_spring(bl, br)
        lft = side[r, col - 1][RIGHT] if left else new_spring(tl, bl)
        rgt = new_spring(tr, br)
        side[r, col] = [top, rgt, bottom, lft]
    surface = np.array([[not linked(r, col, -1, 0), not linked(r, col, 0, 1),
                         not linked(r, col, 1, 0), not linked(r, col, 0, -1)]
                        for r, col in cells], dtype=bool).reshape(-1, 4)
    return _Topology(grid, lattice, springs, corner, side, cells, surface)


def _add_materials(topology: _Topology) -> None:
    """Each voxel's material: its sides' stiffness (rigid keeps the default) and its two
    diagonal springs, voxel by voxel (EvoGym's order)."""
    cs = c.VOXEL_SIZE
    diag = math.sqrt(cs * cs + cs * cs)
    for cell in topology.cells:
        material = topology.grid[cell]
        if material == RIGID:
            k_diag = c.K_RIGID_DIAG
        else:
            k_side = c.K_SOFT_SIDE if material == SOFT else c.K_ACT_SIDE
            k_diag = c.K_SOFT_DIAG if material == SOFT else c.K_ACT_DIAG
            for s in topology.side[cell]:
                topology.springs[s][3] = k_side
        tl, tr, br, bl = topology.corner[cell]
        topology.springs.append([tr, bl, diag, k_diag])
        topology.springs.append([tl, br, diag, k_diag])


def _orient_surface(topology: _Topology) -> None:
    """Outward orientation: surface bottom sides run BR->BL, surface left sides BL->TL."""
    for v, cell in enumerate(topology.cells):
        for s_idx in (BOTTOM, LEFT):
            if topology.surface[v, s_idx]:
                spring = topology.springs[topology.side[cell][s_idx]]
                spring[0], spring[1] = spring[1], spring[0]


def _actuated_springs(topology: _Topology, actuators: list) -> np.ndarray:
    """int32 [S, 2]: the actuators driving each spring (a horizontal actuator its top and
    bottom sides, a vertical one its left and right), -1 for none."""
    out = np.full((len(topology.springs), 2), -1, dtype=np.int32)
    for a_idx, v in enumerate(actuators):
        cell = topology.cells[v]
        sides = topology.side[cell]
        driven = (sides[TOP], sides[BOTTOM]) if topology.grid[cell] == H_ACT else (sides[LEFT], sides[RIGHT])
        for s in driven:
            out[s, 0 if out[s, 0] < 0 else 1] = a_idx
    return out


def _place(topology: _Topology, start: tuple[int, int]) -> np.ndarray:
    """float64 [P, 2] world positions: the lattice translated so that the bottom-left cell is
    at `start` (EvoGym's expressions, so that the positions match its bit for bit)."""
    cs = c.VOXEL_SIZE
    x0, y0 = start[0] * cs, start[1] * cs
    y_top = y0 + topology.grid.shape[0] * cs
    return np.array([(x0 + col * cs, y_top - r * cs) for col, r in topology.lattice], dtype=np.float64)


@dataclass(frozen=True)
class Bodies:
    """A batch of compiled robots padded to the largest one (leading axis: robot).

    Padding entries are zero / -1 and excluded by the `n_*` counts.
    """

    compiled: tuple[CompiledBody, ...]
    n_points: np.ndarray           # int32 [N]
    n_springs: np.ndarray          # int32 [N]
    n_voxels: np.ndarray           # int32 [N]
    n_surface: np.ndarray          # int32 [N]
    n_rigid_sides: np.ndarray      # int32 [N]
    n_actuators: np.ndarray        # int32 [N]
    positions: np.ndarray          # float64 [N, P, 2]
    spring_ends: np.ndarray        # int32 [N, S, 2]
    rest_lengths: np.ndarray       # float64 [N, S]
    stiffness: np.ndarray          # float64 [N, S]
    spring_actuators: np.ndarray   # int32 [N, S, 2]
    voxel_corners: np.ndarray      # int32 [N, V, 4]
    voxel_sides: np.ndarray        # int32 [N, V, 4]
    voxel_surface: np.ndarray      # bool  [N, V, 4]
    voxel_cells: np.ndarray        # int32 [N, V, 2]
    surface_voxels: np.ndarray     # int32 [N, V] voxel indices of surface voxels
    rigid_sides: np.ndarray        # int32 [N, 4V]
    actuator_cells: np.ndarray     # int32 [N, R*C] flat cell index of each actuator (-1 pad)
    voxel_objects: np.ndarray      # int32 [N, V] object of each voxel (0: the robot)
    robot_points: np.ndarray       # int32 [N] the robot's points (the first ones)
    fixed_points: np.ndarray       # int32 [N, F] points that never move (soft terrain), F >= 1
    n_fixed: np.ndarray            # int32 [N]
    anchor_base: np.ndarray        # int32 [N] first point of the soft terrain (-1: none)

    @property
    def size(self) -> int:
        return len(self.compiled)

    @property
    def max_points(self) -> int:
        return self.positions.shape[1]

    @property
    def max_springs(self) -> int:
        return self.rest_lengths.shape[1]

    @property
    def max_voxels(self) -> int:
        return self.voxel_corners.shape[1]

    @property
    def grid(self) -> tuple[int, int]:
        """(rows, cols) of the smallest grid holding every body of the batch."""
        return tuple(int(s) for s in np.max([cb.body.shape for cb in self.compiled], axis=0))


def grid_capacity(grid) -> tuple[int, int, int]:
    """(points, springs, voxels) of a completely filled (rows, cols) grid: the padding every
    batch of that grid shares, so that one compiled simulator serves all of them."""
    rows, cols = grid
    return ((rows + 1) * (cols + 1), rows * (cols + 1) + (rows + 1) * cols + 2 * rows * cols,
            rows * cols)


def check_start_clear(bodies: "Bodies", terrain, start: tuple[int, int]) -> None:
    """Refuses bodies that would start inside the terrain (the robot's voxels at ``start`` on
    fixed voxels): EvoGym would push them out with huge contact forces, not simulate the task.

    Raises:
        InvalidBodyError: naming the first such body and world cell.
    """
    from voxtaichi.morphology import InvalidBodyError

    occupied = terrain.occupancy
    if not occupied[start[0]:, start[1]:].any():   # every body lies up and right of its start
        return
    for i, cb in enumerate(bodies.compiled):
        hit = first_on_terrain(world_cells(cb.body, start), occupied)
        if hit is not None:
            raise InvalidBodyError(f"body {i} overlaps the task's terrain at its start: world cell "
                                   f"{hit} holds a fixed voxel (start cell {tuple(start)})")


def world_cells(grid: np.ndarray, start: tuple[int, int]) -> list[tuple[int, int]]:
    """World cells (x, y) of a grid's voxels, row-major from the top row, with the grid's
    bottom-left cell at `start`."""
    rows = grid.shape[0]
    return [(start[0] + int(c), start[1] + rows - 1 - int(r)) for r, c in np.argwhere(grid != 0)]


def first_on_terrain(cells, occupied: np.ndarray) -> tuple[int, int] | None:
    """The first of `cells` (world (x, y)) that holds a fixed voxel of `occupied` (a terrain's
    occupancy), or None."""
    for x, y in cells:
        if x < occupied.shape[0] and y < occupied.shape[1] and occupied[x, y]:
            return x, y
    return None


def check_grid_fits(grid, task) -> None:
    """Refuses a design space whose full grid, placed at the task's start cell, would overlap
    the task's terrain (its bodies could start inside it), before any work.

    Raises:
        ValueError: naming the grid, the task and the first world cell in the way.
    """
    rows, cols = (int(s) for s in grid)
    x0, y0 = task.start_cell
    occupied = task.terrain.occupancy
    block = occupied[x0:x0 + cols, y0:y0 + rows]
    if block.any():
        x, y = (int(v) for v in np.argwhere(block)[0])
        raise ValueError(f"{rows}x{cols} bodies do not fit {task.name}'s world at its start cell "
                         f"{tuple(task.start_cell)}: world cell ({x0 + x}, {y0 + y}) holds a fixed "
                         f"voxel; use a smaller --grid")


def batch_capacity(bodies: "Bodies") -> tuple[int, int, int]:
    """(points, springs, voxels) a simulator needs for `bodies`: its grid's padding, or more where
    a body has more points than a filled grid (EvoGym keeps two points where voxels touch only at
    a corner: 4x4 and larger bodies can), so that one compiled simulator serves every batch of a
    grid whose bodies fit its padding."""
    points, springs, voxels = grid_capacity(bodies.grid)
    # a scene's passive bodies (the same for every robot of a task) come on top
    extra = np.max([cb.passive_sizes for cb in bodies.compiled], axis=0)
    return (max(points + int(extra[0]), bodies.max_points),
            max(springs + int(extra[1]), bodies.max_springs),
            max(voxels + int(extra[2]), bodies.max_voxels))


def _pad(arrays, fill, dtype):
    n = max(1, max(len(a) for a in arrays))
    tail = arrays[0].shape[1:]
    out = np.full((len(arrays), n) + tail, fill, dtype=dtype)
    for i, a in enumerate(arrays):
        out[i, :len(a)] = a
    return out


def compile_bodies(bodies, min_actuators: int | None = None, start: tuple[int, int] = ROBOT_START) -> Bodies:
    """Compile a sequence of bodies (or an int array [N, R, C]) into one padded batch, each
    with its bottom-left voxel at world cell `start` (a task's `start_cell`). Entries already
    compiled (a `CompiledBody`, e.g. a scene of `voxtaichi.scene`) are taken as they are.

    Raises:
        InvalidBodyError: naming the index of the first invalid body.
    """
    from voxtaichi.morphology import InvalidBodyError

    compiled = []
    for i, body in enumerate(bodies):
        try:
            compiled.append(body if isinstance(body, CompiledBody)
                            else compile_body(body, min_actuators=min_actuators, start=start))
        except InvalidBodyError as err:
            raise InvalidBodyError(f"body {i}: {err}") from None
    if not compiled:
        raise ValueError("no bodies given")
    n_cells = max(cb.body.size for cb in compiled)
    act_cells = [np.array([cb.voxel_cells[v, 0] * cb.body.shape[1] + cb.voxel_cells[v, 1]
                           for v in cb.actuator_voxels], dtype=np.int32).reshape(-1)
                 for cb in compiled]
    act_cells = [np.concatenate([a, np.full(n_cells - len(a), -1, np.int32)]) for a in act_cells]
    return Bodies(
        compiled=tuple(compiled),
        n_points=np.array([cb.n_points for cb in compiled], dtype=np.int32),
        n_springs=np.array([cb.n_springs for cb in compiled], dtype=np.int32),
        n_voxels=np.array([cb.n_voxels for cb in compiled], dtype=np.int32),
        n_surface=np.array([len(cb.surface_voxels) for cb in compiled], dtype=np.int32),
        n_rigid_sides=np.array([len(cb.rigid_sides) for cb in compiled], dtype=np.int32),
        n_actuators=np.array([cb.n_actuators for cb in compiled], dtype=np.int32),
        positions=_pad([cb.positions for cb in compiled], 0.0, np.float64),
        spring_ends=_pad([cb.spring_ends for cb in compiled], 0, np.int32),
        rest_lengths=_pad([cb.rest_lengths for cb in compiled], 1.0, np.float64),
        stiffness=_pad([cb.stiffness for cb in compiled], 0.0, np.float64),
        spring_actuators=_pad([cb.spring_actuators for cb in compiled], -1, np.int32),
        voxel_corners=_pad([cb.voxel_corners for cb in compiled], 0, np.int32),
        voxel_sides=_pad([cb.voxel_sides for cb in compiled], 0, np.int32),
        voxel_surface=_pad([cb.voxel_surface for cb in compiled], False, bool),
        voxel_cells=_pad([cb.voxel_cells for cb in compiled], 0, np.int32),
        surface_voxels=_pad([cb.surface_voxels for cb in compiled], 0, np.int32),
        rigid_sides=_pad([cb.rigid_sides.reshape(-1) for cb in compiled], 0, np.int32),
        actuator_cells=np.stack(act_cells),
        voxel_objects=_pad([cb.objects for cb in compiled], 0, np.int32),
        robot_points=np.array([cb.n_robot_points for cb in compiled], dtype=np.int32),
        fixed_points=_pad([_fixed(cb) for cb in compiled], -1, np.int32),
        n_fixed=np.array([len(_fixed(cb)) for cb in compiled], dtype=np.int32),
        anchor_base=np.array([cb.anchor_base for cb in compiled], dtype=np.int32),
    )


def _fixed(cb: CompiledBody) -> np.ndarray:
    return np.zeros(0, np.int32) if cb.fixed_points is None else cb.fixed_points
