"""Tests for voxtaichi.morphology against brute-force reference implementations."""

import itertools
import time

import numpy as np
import pytest

from voxtaichi import morphology as m

GRIDS = [(1, 1), (1, 3), (2, 2), (2, 3), (3, 2), (3, 3)]
WALKER = [[3, 3, 3], [3, 0, 3], [3, 0, 3]]


def ref_viable(body, min_actuators=3):
    """Reference viability: BFS over non-empty cells plus an actuator count."""
    body = np.asarray(body)
    cells = {tuple(rc) for rc in np.argwhere(body != 0)}
    if not cells or sum(body[rc] in (3, 4) for rc in cells) < min_actuators:
        return False
    seen, queue = set(), [next(iter(cells))]
    while queue:
        r, c = queue.pop()
        if (r, c) in seen:
            continue
        seen.add((r, c))
        queue += [n for n in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)) if n in cells]
    return seen == cells


def ref_neighbours(body):
    """Reference neighbours: every single-cell edit, kept when viable by ref_viable."""
    out = []
    for (r, c), code in itertools.product(np.ndindex(body.shape), range(m.N_MATERIALS)):
        if code != body[r, c]:
            edit = body.copy()
            edit[r, c] = code
            if ref_viable(edit):
                out.append(int("".join(map(str, edit.flat)), 5))
    return sorted(out)


def random_bodies(rng, n, grid):
    # Bias towards actuators so that both viable and non-viable bodies are common.
    return rng.choice(m.N_MATERIALS, size=(n, *grid), p=[0.25, 0.1, 0.1, 0.275, 0.275])


@pytest.mark.parametrize("grid, count", [((2, 2), 112), ((2, 3), 6640), ((3, 2), 6640), ((1, 3), 8)])
def test_viable_counts_small(grid, count):
    ids = m.enumerate_viable(grid)
    assert len(ids) == count
    assert ids.dtype == np.int64 and np.all(np.diff(ids) > 0)
    assert m.is_viable(m.bodies_from_ids(ids, grid)).all()


def test_viable_count_3x3_and_speed():
    m._viable_table.cache_clear()  # time the real computation, not a cached table
    start = time.perf_counter()
    ids = m.enumerate_viable("3x3")
    elapsed = time.perf_counter() - start
    assert len(ids) == 1_305_840
    assert elapsed < 10, f"3x3 enumeration took {elapsed:.1f} s"
    assert np.all(np.diff(ids) > 0)


@pytest.mark.parametrize("grid", [(2, 2), (2, 3), (3, 2)])
def test_enumeration_matches_brute_force(grid):
    ref = [mid for mid in range(5 ** (grid[0] * grid[1])) if ref_viable(m.body_from_id(mid, grid))]
    np.testing.assert_array_equal(m.enumerate_viable(grid), ref)


def test_min_actuators_parameter():
    assert len(m.enumerate_viable("2x2", min_actuators=4)) == 2**4  # all four cells actuators
    assert len(m.enumerate_viable("1x1", min_actuators=0)) == 4  # any non-empty voxel
    assert m.is_viable([[1, 2]], min_actuators=0) and not m.is_viable([[1, 2]])


def test_id_formula_and_round_trip():
    assert m.morphology_id(WALKER) == int("333303303", 5)
    assert m.morphology_id([[0, 0], [0, 1]]) == 1 and m.morphology_id([[1, 0], [0, 0]]) == 125
    rng = np.random.default_rng(0)
    for grid in GRIDS:
        ids = rng.integers(0, 5 ** (grid[0] * grid[1]), 200)
        bodies = m.bodies_from_ids(ids, grid)
        assert bodies.dtype == np.int8 and bodies.shape == (200, *grid)
        np.testing.assert_array_equal(m.morphology_ids(bodies), ids)
        assert m.morphology_id(m.body_from_id(ids[0], grid)) == ids[0]
        assert all(m.morphology_id(b) == int("".join(map(str, b.flat)), 5) for b in bodies[:20])


def test_translation_gives_distinct_ids():
    assert m.morphology_id([[3, 3, 3], [0, 0, 0]]) != m.morphology_id([[0, 0, 0], [3, 3, 3]])


def test_ids_out_of_range():
    with pytest.raises(ValueError, match="out of range for grid 2x2"):
        m.body_from_id(5**4, "2x2")
    with pytest.raises(ValueError, match="out of range"):
        m.bodies_from_ids([0, -1], (3, 3))
    with pytest.raises(ValueError, match="out of range"):
        m.neighbours([5**9], "3x3")


@pytest.mark.parametrize("body, pattern", [
    ([[3, 3, 3], [3, 0, 3], [3, 0, 7]], r"codes must be in 0\.\.4, got 7 at row 2, col 2"),
    ([[3, 3, -1]], r"codes must be in 0\.\.4, got -1"),
    ([[3, 0, 3], [3, 0, 3]], r"not 4-connected \(2 separate groups\)"),
    ([[3, 0, 3], [0, 3, 0]], r"not 4-connected \(3 separate groups\)"),
    ([[3, 3, 1], [2, 0, 1]], r"at least 3 actuator voxels \(codes 3 or 4\), has 2"),
    ([[0, 0], [0, 0]], r"empty"),
    (np.zeros((11, 3), int), r"shape \[R, C\] with 1<=R,C<=10, got shape \(11, 3\)"),
    ([3, 3, 3], r"got shape \(3,\)"),
    ([[3.0, 3.5, 3.0]], r"integral"),
    ([[True, True, True]], r"integers, got dtype bool"),
    ([[3, 3], [3]], r"unequal lengths"),
])
def test_validation_errors(body, pattern):
    with pytest.raises(m.InvalidBodyError, match="^invalid body: .*" + pattern):
        m.validate_body(body)


def test_validate_accepts_and_copies():
    src = np.array(WALKER, np.int64)
    out = m.validate_body(src)
    assert out.dtype == np.int8 and np.array_equal(out, src)
    out[0, 0] = 0
    assert src[0, 0] == 3
    assert np.array_equal(m.validate_body(np.array(WALKER, float)), WALKER)
    assert np.array_equal(m.validate_body([[1, 2]], min_actuators=0), [[1, 2]])
    assert issubclass(m.InvalidBodyError, ValueError)


@pytest.mark.parametrize("grid", [(2, 2), (2, 3), (3, 2), (3, 3)])
def test_is_viable_matches_bfs(grid):
    bodies = random_bodies(np.random.default_rng(1), 1000, grid)
    got = m.is_viable(bodies)
    ref = np.array([ref_viable(b) for b in bodies])
    np.testing.assert_array_equal(got, ref)
    assert 0 < ref.sum() < len(ref)  # the sample exercises both outcomes
    assert m.is_viable(bodies[0]) == ref[0] and m.is_viable(bodies[0]).shape == ()


def test_is_viable_rejects_bad_codes():
    with pytest.raises(m.InvalidBodyError, match="got 5 at body 1, row 0, col 1"):
        m.is_viable([[[3, 3]], [[3, 5]]])


def test_neighbours_match_brute_force_3x3():
    rng = np.random.default_rng(2)
    viable = m.enumerate_viable("3x3")
    ids = np.concatenate([rng.choice(viable, 200), rng.integers(0, 5**9, 100)])  # incl. non-viable
    offsets, nbrs = m.neighbours(ids, "3x3")
    assert offsets.shape == (len(ids) + 1,) and offsets[0] == 0 and offsets[-1] == len(nbrs)
    for i, body in enumerate(m.bodies_from_ids(ids, "3x3")):
        assert nbrs[offsets[i]:offsets[i + 1]].tolist() == ref_neighbours(body)


def test_neighbours_whole_2x2_space():
    all_ids = np.arange(5**4)
    offsets, nbrs = m.neighbours(all_ids, (2, 2))
    for i, body in enumerate(m.bodies_from_ids(all_ids, (2, 2))):
        assert nbrs[offsets[i]:offsets[i + 1]].tolist() == ref_neighbours(body)


@pytest.mark.parametrize("grid", [(2, 3), (3, 2), (3, 3)])
def test_neighbour_relation_properties(grid):
    ids = m.enumerate_viable(grid)
    if grid == (3, 3):
        ids = ids[::50]  # rows of the full relation, checked against the full viable set
    offsets, nbrs = m.neighbours(ids, grid)
    src = np.repeat(ids, np.diff(offsets))
    assert m.is_viable(m.bodies_from_ids(nbrs, grid)).all()
    assert np.all((m.bodies_from_ids(src, grid) != m.bodies_from_ids(nbrs, grid)).sum((1, 2)) == 1)
    row_sorted = np.diff(nbrs) > 0
    assert np.all(row_sorted | (np.diff(src) != 0))  # strictly ascending within each row
    # Symmetry: b lists a for every edge a -> b.
    back_off, back = m.neighbours(nbrs, grid)
    hits = [src[k] in back[back_off[k]:back_off[k + 1]] for k in range(0, len(src), 97)]
    assert all(hits)
    if grid != (3, 3):  # full relation: the edge set equals its transpose
        edges = set(zip(src.tolist(), nbrs.tolist()))
        assert edges == {(b, a) for a, b in edges}


def test_neighbours_of():
    expected = ref_neighbours(np.array(WALKER))
    assert m.neighbours_of(WALKER).tolist() == expected
    assert m.neighbours_of(m.morphology_id(WALKER), "3x3").tolist() == expected
    assert m.neighbours_of([[3, 3], [3, 3]]).tolist() == ref_neighbours(np.full((2, 2), 3))
    with pytest.raises(ValueError, match="needs the grid"):
        m.neighbours_of(5)


def test_count_materials():
    bodies = np.array([[[3, 4, 1], [2, 0, 0]], [[0, 0, 0], [3, 3, 3]]])
    counts = m.count_materials(bodies)
    np.testing.assert_array_equal(counts["n_active"], [2, 3])
    np.testing.assert_array_equal(counts["n_passive"], [2, 0])
    np.testing.assert_array_equal(counts["n_voxels"], [4, 3])
    assert int(m.count_materials(WALKER)["n_active"]) == 7


def test_parse_format_round_trip():
    body = m.parse_body("3,3,3/3,0,3/3,0,3")
    assert body.dtype == np.int8 and np.array_equal(body, WALKER)
    assert m.format_body(body) == "3,3,3/3,0,3/3,0,3"
    assert np.array_equal(m.parse_body(" 4, 4 / 4, 1 "), [[4, 4], [4, 1]])
    for mid in m.enumerate_viable("2x3")[::97]:
        b = m.body_from_id(mid, "2x3")
        assert np.array_equal(m.parse_body(m.format_body(b)), b)


@pytest.mark.parametrize("text, pattern", [
    ("", "expected rows separated by '/'"),
    ("3,3,3/3,3", "row 1 has 2 cells, row 0 has 3"),
    ("3,x,3/3,3,3", "cell 'x' at row 0, col 1 is not a material code"),
    ("3;3;3", "is not a material code"),
    ("3,3,3/", "row 1 has 1 cells"),
    ("3,3,9", r"codes must be in 0\.\.4, got 9"),
    ("3,0,3/3,0,3", "not 4-connected"),
])
def test_parse_body_errors(text, pattern):
    with pytest.raises(m.InvalidBodyError, match=pattern):
        m.parse_body(text)


def test_parse_grid():
    assert m.parse_grid("3x3") == (3, 3) and m.parse_grid("2x3") == (2, 3) and m.parse_grid("3X2") == (3, 2)
    for bad in ["6x6", "3", "3x", "axb", "0x2", "2x2x2"]:
        with pytest.raises(ValueError, match="invalid grid"):
            m.parse_grid(bad)
