"""EvoGym voxel bodies: validation, base-5 morphology ids, viability and one-voxel neighbourhoods.

Design spaces name their viability rule by their grid (`viability_actuators`): the paper's on its
spaces (sides up to 3: 4-connected with at least 3 actuators), EvoGym's beyond (connected, at
least one actuator). Spaces of up to 9 cells are enumerated (`enumerate_viable`); larger ones,
EvoGym's 5x5 among them, are sampled as EvoGym's `sample_robot` samples them (`sample_bodies`,
`sample_viable_ids`), and viability and neighbourhoods are computed body by body.
"""

from __future__ import annotations

import functools

import numpy as np

EMPTY, RIGID, SOFT, H_ACT, V_ACT = 0, 1, 2, 3, 4
FIXED = 5  # EvoGym's fixed voxels: world objects only, never a robot's
N_MATERIALS = 5
ACTUATORS = (H_ACT, V_ACT)
MAX_SIDE = 5  # design spaces with ids: base-5 ids of 5x5 bodies (5**25) still fit an int64
PAPER_SIDE = 3  # the paper's spaces (up to 3x3) keep its rule; larger ones take EvoGym's
ENUMERABLE_CELLS = 9  # spaces of up to 9 cells are enumerated (5**9 ids: a lookup table)
MAX_BODY_SIDE = 10  # bodies the simulator takes (EvoGym's design spaces are 5x5 and larger)

# _ALT[d] = the four codes other than d, ascending: the one-voxel edits of a cell holding d.
_ALT = np.array([[c for c in range(N_MATERIALS) if c != d] for d in range(N_MATERIALS)], np.int64)
_CHUNK = 1 << 17  # ids per batch in neighbours(): bounds the [chunk, 4*R*C] candidate arrays.


class InvalidBodyError(ValueError):
    """A body breaks one of EvoGym's rules; the message names the rule."""


def viability_actuators(grid) -> int:
    """The fewest actuators a viable body of `grid` has: 3 on the paper's spaces (sides up to
    3), 1 (EvoGym's rule) on larger ones."""
    rows, cols = (int(s) for s in grid)
    return 3 if max(rows, cols) <= PAPER_SIDE else 1


def viability_rule(grid) -> str:
    """The viability rule of a design space, in words."""
    n = viability_actuators(grid)
    whose = "the paper's rule" if n == 3 else "EvoGym's rule"
    return f"4-connected voxels and at least {n} actuator{'s' * (n > 1)} ({whose})"


def _actuators(min_actuators, grid) -> int:
    return viability_actuators(grid) if min_actuators is None else int(min_actuators)


def enumerable(grid) -> bool:
    """Whether a design space is small enough to enumerate (at most ENUMERABLE_CELLS cells)."""
    rows, cols = grid_shape(grid)
    return rows * cols <= ENUMERABLE_CELLS


def parse_grid(text: str, max_side: int = MAX_SIDE) -> tuple[int, int]:
    """Parses a CLI grid such as "3x3" or "2x3" (rows x cols).

    Args:
        max_side: the largest R and C (design spaces: ``MAX_SIDE``; bodies the simulator
            takes: ``MAX_BODY_SIDE``).

    Raises:
        ValueError: if the text is not "RxC" with 1 <= R, C <= max_side.
    """
    parts = str(text).strip().lower().split("x")
    try:
        grid = tuple(int(p) for p in parts)
    except ValueError:
        grid = ()
    if len(grid) != 2 or not all(1 <= s <= max_side for s in grid):
        raise ValueError(f"invalid grid {text!r}: expected 'RxC' with 1<=R,C<={max_side}, e.g. '3x3'")
    return grid


def design_grid(grid, min_actuators: int | None = None) -> tuple[int, int]:
    """A grid that bodies are searched on: `grid_shape`, and at least one viable body (as many
    cells as the actuators viability needs).

    Raises:
        ValueError: if the grid is malformed, out of range or holds no viable body.
    """
    n_rows, n_cols = grid_shape(grid)
    min_actuators = _actuators(min_actuators, (n_rows, n_cols))
    if n_rows * n_cols < min_actuators:
        raise ValueError(f"grid {n_rows}x{n_cols} holds no viable body: a body needs at least "
                         f"{min_actuators} actuator voxels, so at least {min_actuators} cells")
    return n_rows, n_cols


def grid_shape(grid) -> tuple[int, int]:
    """Normalises a grid given as "RxC" text or an (R, C) pair to (R, C), so every API accepts both.

    Raises:
        ValueError: if the grid is malformed or out of range (see `parse_grid`).
    """
    if isinstance(grid, str):
        return parse_grid(grid)
    try:
        r, c = (int(s) for s in grid)
    except (TypeError, ValueError):
        raise ValueError(f"invalid grid {grid!r}: expected (R, C) or 'RxC'") from None
    return parse_grid(f"{r}x{c}")


def _asarray(bodies) -> np.ndarray:
    """np.asarray, reporting ragged nested lists as an InvalidBodyError."""
    try:
        return np.asarray(bodies)
    except ValueError:
        raise InvalidBodyError("invalid body: rows have unequal lengths") from None


def _as_batch(bodies) -> tuple[np.ndarray, tuple[int, ...]]:
    """Checks one body [R, C] or a batch [N, R, C]; returns int8 [N, R, C] and the leading shape."""
    a = _asarray(bodies)
    return (_as_codes(a[None], 3), ()) if a.ndim == 2 else (_as_codes(a, 3), a.shape[:1])


def _as_codes(bodies, ndim: int) -> np.ndarray:
    """Checks the form of bodies (shape, integer dtype, codes 0..4), not their structure.

    Args:
        bodies: array-like of shape [R, C] (ndim=2) or [N, R, C] (ndim=3).
        ndim: expected number of dimensions.

    Returns:
        An int8 copy, so later arithmetic cannot overflow or alias the caller's data.
    """
    a = _asarray(bodies)
    shape_txt = "[R, C]" if ndim == 2 else "[N, R, C]"
    if a.ndim != ndim or not all(1 <= s <= MAX_BODY_SIDE for s in a.shape[-2:]):
        raise InvalidBodyError(f"invalid body: expected a {ndim}-D integer array of shape {shape_txt} "
                               f"with 1<=R,C<={MAX_BODY_SIDE}, got shape {a.shape}")
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a) & (a == np.round(a))):
            raise InvalidBodyError("invalid body: float material codes must be integral")
    elif a.dtype.kind not in "iu":
        raise InvalidBodyError(f"invalid body: material codes must be integers, got dtype {a.dtype}")
    bad = np.argwhere((a < 0) | (a >= N_MATERIALS))
    if len(bad):
        where = ", ".join(f"{n} {i}" for n, i in zip(("body", "row", "col")[3 - ndim:], bad[0]))
        raise InvalidBodyError(f"invalid body: material codes must be in 0..{N_MATERIALS - 1}, "
                               f"got {a[tuple(bad[0])]:g} at {where}")
    return a.astype(np.int8)


def _n_groups(occupied: np.ndarray) -> int:
    """Counts the 4-connected groups of True cells in a small 2-D mask (flood fill)."""
    rows, cols = occupied.shape
    seen = ~occupied
    groups = 0
    for start in zip(*np.nonzero(~seen)):
        if seen[start]:
            continue
        groups += 1
        stack = [start]
        seen[start] = True
        while stack:
            r, c = stack.pop()
            for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                if 0 <= nr < rows and 0 <= nc < cols and not seen[nr, nc]:
                    seen[nr, nc] = True
                    stack.append((nr, nc))
    return groups


def validate_body(body, min_actuators: int | None = None) -> np.ndarray:
    """Checks a body against EvoGym's rules, so bad bodies fail before reaching the simulator.

    Args:
        body: [R, C] array-like of material codes; float arrays are accepted only if integral.
        min_actuators: minimum number of actuator voxels (codes 3 or 4); 0 disables the rule;
            None: the rule of the body's grid (`viability_actuators`).

    Returns:
        An int8 copy of the body.

    Raises:
        InvalidBodyError: naming the first rule broken (form, empty, connectivity, actuators);
            row/col positions in messages are 0-based.
    """
    b = _as_codes(body, 2)
    occupied = b != EMPTY
    if not occupied.any():
        raise InvalidBodyError("invalid body: body is empty (all voxels are 0)")
    groups = _n_groups(occupied)
    if groups != 1:
        raise InvalidBodyError(f"invalid body: voxels are not 4-connected ({groups} separate groups)")
    n_act = int(np.isin(b, ACTUATORS).sum())
    min_actuators = _actuators(min_actuators, b.shape)
    if n_act < min_actuators:
        raise InvalidBodyError(f"invalid body: needs at least {min_actuators} actuator voxels "
                               f"(codes 3 or 4), has {n_act}")
    return b


def parse_body(text: str, min_actuators: int | None = None) -> np.ndarray:
    """Parses and validates a CLI body such as "3,3,3/3,0,3/3,0,3" (rows '/', cells ',').

    Raises:
        InvalidBodyError: if the text is malformed or the body breaks a rule.
    """
    if not isinstance(text, str) or not text.strip():
        raise InvalidBodyError(f"invalid body text {text!r}: expected rows separated by '/' "
                               "and cells by ',', e.g. '3,3,3/3,0,3/3,0,3'")
    rows = [row.split(",") for row in text.strip().split("/")]
    for r, row in enumerate(rows):
        if len(row) != len(rows[0]):
            raise InvalidBodyError(f"invalid body text {text!r}: row {r} has {len(row)} cells, "
                                   f"row 0 has {len(rows[0])}")
        for c, cell in enumerate(row):
            if not cell.strip().isdigit():
                raise InvalidBodyError(f"invalid body text {text!r}: cell {cell.strip()!r} at "
                                       f"row {r}, col {c} is not a material code 0..4")
    return validate_body([[int(cell) for cell in row] for row in rows], min_actuators)


def format_body(body) -> str:
    """Formats a body as CLI text, the inverse of parse_body (e.g. "3,3,3/3,0,3/3,0,3")."""
    return "/".join(",".join(str(v) for v in row) for row in _as_codes(body, 2))


def _weights(n_cells: int) -> np.ndarray:
    """Place values 5**(n-1-p) of cell p in a row-major body: the first cell is most significant."""
    return N_MATERIALS ** np.arange(n_cells - 1, -1, -1, dtype=np.int64)


MAX_ID_CELLS = 25  # 5**25 < 2**63: ids exist for bodies of up to 5x5 cells


def morphology_ids(bodies) -> np.ndarray:
    """Ids of bodies [N, R, C] (base-5 read row-major), as int64 [N].

    Raises:
        InvalidBodyError: for bodies of more than ``MAX_ID_CELLS`` cells (their ids overflow).
    """
    b = _as_codes(bodies, 3)
    if b.shape[1] * b.shape[2] > MAX_ID_CELLS:
        raise InvalidBodyError(f"morphology ids exist for bodies of at most {MAX_ID_CELLS} cells "
                               f"(5x5), got {b.shape[1]}x{b.shape[2]}")
    return b.reshape(-1, b.shape[1] * b.shape[2]).astype(np.int64) @ _weights(b.shape[1] * b.shape[2])


def morphology_id(body) -> int:
    """Id of one body [R, C]: int("".join(map(str, body.flat)), 5)."""
    return int(morphology_ids(_as_codes(body, 2)[None])[0])


def _check_ids(ids, grid: tuple[int, int]) -> np.ndarray:
    """Returns ids as int64 [N], raising ValueError for non-integers or ids outside the grid."""
    a = np.asarray(ids)
    if a.shape == (0,):
        a = a.astype(np.int64)  # np.asarray([]) is float64
    if a.dtype.kind not in "iu" or a.ndim != 1:
        raise ValueError(f"morphology ids must be a 1-D integer array, got dtype {a.dtype}, shape {a.shape}")
    n_ids = N_MATERIALS ** (grid[0] * grid[1])
    bad = (a < 0) | (a >= n_ids)
    if bad.any():
        raise ValueError(f"morphology id {a[bad][0]} out of range for grid {grid[0]}x{grid[1]} "
                         f"(valid 0..{n_ids - 1})")
    return a.astype(np.int64)


def _digits(ids: np.ndarray, n_cells: int) -> np.ndarray:
    """Decodes valid int64 ids [N] into row-major material codes int8 [N, n_cells]."""
    return (ids[:, None] // _weights(n_cells) % N_MATERIALS).astype(np.int8)


def bodies_from_ids(ids, grid) -> np.ndarray:
    """Bodies int8 [N, R, C] for ids [N] on grid (R, C) or "RxC"."""
    grid = grid_shape(grid)
    ids = _check_ids(ids, grid)
    return _digits(ids, grid[0] * grid[1]).reshape(len(ids), *grid)


def body_from_id(mid: int, grid) -> np.ndarray:
    """Body int8 [R, C] for one id on grid (R, C) or "RxC"."""
    return bodies_from_ids([mid], grid)[0]


@functools.lru_cache(maxsize=None)
def _connected_table(grid: tuple[int, int]) -> np.ndarray:
    """connected[mask]: whether occupancy bitmask (bit p = cell p) is non-empty and 4-connected.

    Connectivity depends only on occupancy, so 2**(R*C) <= 512 flood fills cover every body.
    """
    n_cells = grid[0] * grid[1]
    masks = np.arange(2**n_cells)[:, None] >> np.arange(n_cells) & 1
    table = np.array([_n_groups(m.reshape(grid).astype(bool)) == 1 for m in masks])
    table.setflags(write=False)
    return table


_TABLE_CELLS = 12  # connectivity by table up to 2**12 occupancy masks, body by body beyond


def _connected_batch(occupied: np.ndarray) -> np.ndarray:
    """Whether each occupancy grid bool [N, R, C] is non-empty and 4-connected: the largest
    cell label spreads to its occupied neighbours until nothing changes (a flood fill of the
    whole batch at once)."""
    n, rows, cols = occupied.shape
    labels = np.where(occupied, np.arange(1, rows * cols + 1).reshape(rows, cols), 0)
    while True:
        spread = labels.copy()
        spread[:, 1:] = np.maximum(spread[:, 1:], labels[:, :-1])
        spread[:, :-1] = np.maximum(spread[:, :-1], labels[:, 1:])
        spread[:, :, 1:] = np.maximum(spread[:, :, 1:], labels[:, :, :-1])
        spread[:, :, :-1] = np.maximum(spread[:, :, :-1], labels[:, :, 1:])
        spread = np.where(occupied, spread, 0)
        if np.array_equal(spread, labels):
            break
        labels = spread
    top = labels.reshape(n, -1).max(1)
    return (top > 0) & ((labels == top[:, None, None]) | ~occupied).all(axis=(1, 2))


def _viable_codes(codes: np.ndarray, grid: tuple[int, int], min_actuators: int) -> np.ndarray:
    """Viability of flattened bodies int8 [N, R*C]: connectivity (a table lookup on small grids,
    a flood fill of the batch on larger ones) plus the actuator count."""
    enough = (codes >= H_ACT).sum(1) >= min_actuators
    if codes.shape[1] <= _TABLE_CELLS:
        mask = (codes != EMPTY) @ (1 << np.arange(codes.shape[1], dtype=np.int64))
        return _connected_table(grid)[mask] & enough
    return enough & _connected_batch((codes != EMPTY).reshape(-1, *grid))


def is_viable(bodies, min_actuators: int | None = None) -> np.ndarray:
    """Viability (4-connected and >= min_actuators actuators; None: the grid's rule) of bodies
    [N, R, C] or one [R, C].

    Returns:
        bool array of shape bodies.shape[:-2]. Bad codes or shapes still raise InvalidBodyError.
    """
    b, shape = _as_batch(bodies)
    return _viable_codes(b.reshape(-1, b.shape[1] * b.shape[2]), b.shape[1:],
                         _actuators(min_actuators, b.shape[1:])).reshape(shape)


@functools.lru_cache(maxsize=None)
def _viable_table(grid: tuple[int, int], min_actuators: int) -> np.ndarray:
    """viable[id] over all 5**(R*C) ids of a grid (1.95 MB for 3x3), for O(1) lookups."""
    n_cells = grid[0] * grid[1]
    table = np.zeros(N_MATERIALS**n_cells, bool)
    for start in range(0, len(table), _CHUNK * 8):  # chunked to bound the digits array
        ids = np.arange(start, min(start + _CHUNK * 8, len(table)), dtype=np.int64)
        table[ids] = _viable_codes(_digits(ids, n_cells), grid, min_actuators)
    table.setflags(write=False)
    return table


class NotEnumerableError(ValueError):
    """A design space too large to enumerate (more than ENUMERABLE_CELLS cells)."""


def check_enumerable(grid, what: str = "enumerate") -> tuple[int, int]:
    """The grid, if its space can be enumerated.

    Raises:
        NotEnumerableError: in one line, saying how to sample the space instead.
    """
    rows, cols = grid_shape(grid)
    if not enumerable((rows, cols)):
        raise NotEnumerableError(
            f"the {rows}x{cols} design space holds 5^{rows * cols} bodies, too many to {what}: "
            f"sample it (--sample N) or name its bodies (--ids FILE)")
    return rows, cols


def enumerate_viable(grid, min_actuators: int | None = None) -> np.ndarray:
    """Sorted int64 ids of every viable body on grid (R, C) or "RxC" (1,305,840 for 3x3).

    Raises:
        NotEnumerableError: for a grid of more than ENUMERABLE_CELLS cells.
    """
    grid = check_enumerable(grid)
    return np.flatnonzero(_viable_table(grid, _actuators(min_actuators, grid))).astype(np.int64)


def neighbours(ids, grid, min_actuators: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Viable bodies one voxel edit away from each id, in CSR form.

    A neighbour changes exactly one cell to any other code, i.e. id + (new - old) * 5**pos,
    so all 4*R*C candidates per id are computed at once and checked in the viable table (on
    spaces too large for one, body by body).

    Returns:
        (offsets int64 [M+1], neighbour_ids int64 [K]); row i is
        neighbour_ids[offsets[i]:offsets[i+1]], sorted ascending.
    """
    grid = grid_shape(grid)
    ids = _check_ids(ids, grid)
    n_cells = grid[0] * grid[1]
    min_actuators = _actuators(min_actuators, grid)
    table = _viable_table(grid, min_actuators) if enumerable(grid) else None
    steps = _weights(n_cells)[:, None]
    counts, chunks = [], []
    for start in range(0, len(ids), _CHUNK):
        chunk = ids[start:start + _CHUNK]
        codes = _digits(chunk, n_cells)
        cand = chunk[:, None, None] + (_ALT[codes] - codes[..., None]) * steps
        cand = np.sort(cand.reshape(len(chunk), -1), axis=1)
        if table is not None:
            ok = table[cand]
        else:
            ok = _viable_codes(_digits(cand.reshape(-1), n_cells), grid,
                               min_actuators).reshape(cand.shape)
        counts.append(ok.sum(1))
        chunks.append(cand[ok])
    offsets = np.zeros(len(ids) + 1, np.int64)
    np.cumsum(np.concatenate(counts or [np.zeros(0, np.int64)]), out=offsets[1:])
    return offsets, np.concatenate(chunks or [np.zeros(0, np.int64)])


def neighbours_of(body_or_id, grid=None, min_actuators: int | None = None) -> np.ndarray:
    """Sorted viable one-voxel neighbours of one body [R, C] (grid inferred) or one id (grid needed)."""
    if np.ndim(body_or_id) == 0:
        if grid is None:
            raise ValueError("neighbours_of(id) needs the grid, e.g. grid='3x3'")
        mid = body_or_id
    else:
        body = _as_codes(body_or_id, 2)
        grid, mid = body.shape, morphology_id(body)
    return neighbours([mid], grid, min_actuators)[1]


def count_materials(bodies) -> dict[str, np.ndarray]:
    """Voxel counts per body, used as MAP-Elites descriptors and landscape-table columns.

    Args:
        bodies: [N, R, C] or one [R, C].

    Returns:
        dict of int64 arrays of shape bodies.shape[:-2]: n_active (codes 3, 4),
        n_passive (codes 1, 2) and n_voxels (all non-empty).
    """
    b, shape = _as_batch(bodies)
    n_active = (b >= H_ACT).sum((1, 2))
    n_voxels = (b != EMPTY).sum((1, 2))
    return {"n_active": n_active.reshape(shape), "n_passive": (n_voxels - n_active).reshape(shape),
            "n_voxels": n_voxels.reshape(shape)}


EVOGYM_SAMPLE_ODDS = (0.6, 0.2, 0.2, 0.2, 0.2)
"""EvoGym's ``sample_robot``: relative odds of empty, rigid, soft, horizontal and vertical
actuator for every cell, a body drawn again until it is viable."""


def sample_bodies(grid, n: int, rng: np.random.Generator, min_actuators: int | None = None,
                  odds=EVOGYM_SAMPLE_ODDS) -> np.ndarray:
    """``n`` random viable bodies int8 [n, R, C] of a grid of any size (up to ``MAX_BODY_SIDE``),
    drawn as EvoGym's ``sample_robot`` draws them: each cell from ``odds``, the whole body
    drawn again until it is viable (connected, with ``min_actuators`` actuators: 1 is EvoGym's
    rule, 3 the paper's; None: the grid's). Depends only on the generator's state.
    """
    rows, cols = (int(s) for s in grid)
    min_actuators = _actuators(min_actuators, (rows, cols))
    if not (1 <= rows <= MAX_BODY_SIDE and 1 <= cols <= MAX_BODY_SIDE) or rows * cols < min_actuators:
        raise ValueError(f"no viable {rows}x{cols} body with {min_actuators} actuators to sample")
    p = np.asarray(odds, np.float64) / np.sum(odds)
    out = []
    while len(out) < n:
        batch = rng.choice(N_MATERIALS, size=(max(8, 2 * (n - len(out))), rows, cols), p=p)
        out += [b for b, ok in zip(batch, is_viable(batch, min_actuators)) if ok]
    return np.stack(out[:n]).astype(np.int8)


def full_connections(body) -> np.ndarray:
    """EvoGym's ``connections`` of a body with every 4-adjacent pair of voxels connected:
    int64 (2, k), voxels by their index in the row-major flattened body."""
    b = np.asarray(body)
    rows, cols = b.shape
    pairs = [(r * cols + c, rr * cols + cc) for r in range(rows) for c in range(cols) if b[r, c]
             for rr, cc in ((r, c + 1), (r + 1, c)) if rr < rows and cc < cols and b[rr, cc]]
    return np.array(pairs, np.int64).reshape(-1, 2).T


def check_connections(body, connections) -> None:
    """Accepts EvoGym's ``connections`` argument where it connects every 4-adjacent pair of
    voxels (EvoGym's default, and the only model this simulator has); None means that too.

    Raises:
        InvalidBodyError: for connections that leave adjacent voxels unconnected or join voxels
            that are not adjacent, naming one such pair.
    """
    if connections is None:
        return
    given = np.asarray(connections)
    if given.ndim != 2 or given.shape[0] != 2:
        raise InvalidBodyError(f"connections must be a (2, k) array of voxel index pairs, got shape "
                               f"{given.shape}")
    full = {tuple(p) for p in np.sort(full_connections(body).T, axis=1).tolist()}
    pairs = {tuple(p) for p in np.sort(given.T, axis=1).tolist()}
    if full - pairs:
        a, b = min(full - pairs)
        raise InvalidBodyError(f"connections leave adjacent voxels {a} and {b} unconnected; only "
                               "full connectivity of adjacent voxels is simulated")
    if pairs - full:
        a, b = min(pairs - full)
        raise InvalidBodyError(f"connections join voxels {a} and {b}, which are not adjacent voxels "
                               "of the body")


def sample_viable_ids(grid, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` distinct viable body ids of a design space, sorted: drawn uniformly from the
    enumerated space where it can be enumerated, else by `sample_bodies` (EvoGym's
    ``sample_robot``), bodies drawn again until ``n`` distinct ones are found.

    Raises:
        ValueError: if the enumerated space holds fewer than ``n`` viable bodies.
    """
    grid = grid_shape(grid)
    if enumerable(grid):
        ids = enumerate_viable(grid)
        if n > len(ids):
            raise ValueError(f"sample={n} exceeds the {len(ids)} viable {grid[0]}x{grid[1]} bodies")
        return np.sort(rng.choice(ids, n, replace=False))
    chosen: dict[int, None] = {}
    while len(chosen) < n:
        for mid in morphology_ids(sample_bodies(grid, n - len(chosen), rng)):
            chosen.setdefault(int(mid))
    return np.array(sorted(chosen), np.int64)
