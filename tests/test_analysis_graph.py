"""The morphology graph, local maxima and BFS distances against brute force (loops, networkx)."""

import itertools

import networkx as nx
import numpy as np
import pytest

from analysis import graph as mg
from voxtaichi.morphology import body_from_id, is_viable, morphology_id


def _brute_graph(grid):
    """networkx graph of viable bodies joined by single-cell changes, built by loops."""
    rows, cols = grid
    g = nx.Graph()
    for codes in itertools.product(range(5), repeat=rows * cols):
        body = np.array(codes).reshape(grid)
        if not is_viable(body):
            continue
        a = morphology_id(body)
        g.add_node(a)
        for r, c, m in itertools.product(range(rows), range(cols), range(5)):
            if m != body[r, c]:
                other = body.copy()
                other[r, c] = m
                if is_viable(other):
                    g.add_edge(a, morphology_id(other))
    return g


@pytest.fixture(scope="module")
def g22():
    return mg.morphology_graph("2x2"), _brute_graph((2, 2))


def test_graph_matches_brute_force(g22):
    g, brute = g22
    assert g.n_nodes == brute.number_of_nodes() == 112
    assert np.array_equal(g.ids, sorted(brute.nodes))
    edges = {(int(g.ids[i]), int(g.ids[j])) for i in range(g.n_nodes)
             for j in g.indices[g.indptr[i]:g.indptr[i + 1]]}
    assert edges == {e for a, b in brute.edges for e in ((a, b), (b, a))}
    assert g.n_edges == 2 * brute.number_of_edges()


def test_graph_2x3_edge_count_and_symmetry():
    g = mg.morphology_graph("2x3")
    assert g.n_nodes == 6640
    src = np.repeat(np.arange(g.n_nodes), g.degree())
    forward = set(zip(src.tolist(), g.indices.tolist()))
    assert all((b, a) in forward for a, b in forward)


def _fitness(n, seed, ties=False):
    rng = np.random.default_rng(seed)
    f = rng.normal(size=n)
    return np.round(f, 1) if ties else f


@pytest.mark.parametrize("ties", [False, True])
def test_local_maxima_and_distances_match_networkx(g22, ties):
    g, brute = g22
    f = _fitness(g.n_nodes, 3, ties)
    value = dict(zip(g.ids.tolist(), f))
    lm = mg.local_maxima(g, f)
    brute_lm = {n for n in brute if all(value[m] <= value[n] for m in brute[n])}
    assert set(g.ids[lm].tolist()) == brute_lm
    dist = mg.bfs_distances(g, lm)
    lengths = nx.multi_source_dijkstra_path_length(brute, brute_lm)
    assert dist.tolist() == [lengths[i] for i in g.ids.tolist()]
    # uphill: fewest strictly improving moves to any local maximum, by BFS per node
    uphill = nx.DiGraph([(a, b) for a, b in brute.to_directed().edges if value[b] > value[a]])
    uphill.add_nodes_from(brute)
    up = mg.uphill_steps(g, f)
    for node, steps in zip(g.ids.tolist(), up.tolist()):
        reach = nx.single_source_shortest_path_length(uphill, node)
        assert steps == min(d for n, d in reach.items() if n in brute_lm)


def test_steepest_ascent_follows_best_neighbour(g22):
    g, brute = g22
    f = _fitness(g.n_nodes, 5)
    value = dict(zip(g.ids.tolist(), f))
    for start in range(0, g.n_nodes, 7):
        node, steps = int(g.ids[start]), 0
        while True:
            best = max(brute[node], key=lambda m: (value[m], -m))
            if value[best] <= value[node]:
                break
            node, steps = best, steps + 1
        assert mg.steepest_ascent_steps(g, f, [start])[0] == steps
    lm = np.flatnonzero(mg.local_maxima(g, f))
    assert np.all(mg.steepest_ascent_steps(g, f, lm) == 0)
    assert np.all(mg.steepest_ascent_steps(g, f, np.arange(g.n_nodes)) >= mg.uphill_steps(g, f))


def test_nan_fitness_is_minus_infinity(g22):
    g, _ = g22
    f = _fitness(g.n_nodes, 1)
    f[::3] = np.nan
    same = np.where(np.isnan(f), -np.inf, f)
    assert np.array_equal(mg.local_maxima(g, f), mg.local_maxima(g, same))


def test_index_of_and_bad_ids(g22):
    g, _ = g22
    assert g.ids[g.index_of(g.ids[[5, 0]])].tolist() == g.ids[[5, 0]].tolist()
    with pytest.raises(ValueError, match="not a viable 2x2 body"):
        g.index_of([0])
    with pytest.raises(ValueError, match="fitness has 3 values"):
        mg.local_maxima(g, [1.0, 2.0, 3.0])


def test_disk_cache_round_trip(tmp_path):
    mg._graph_in_memory.cache_clear()
    first = mg.morphology_graph("2x2", tmp_path)
    files = list(tmp_path.glob("morphology-graph-*2x2.npz"))
    assert len(files) == 1
    mg._graph_in_memory.cache_clear()
    again = mg.morphology_graph("2x2", tmp_path)
    assert np.array_equal(first.indices, again.indices) and np.array_equal(first.indptr, again.indptr)
    files[0].write_bytes(b"broken")
    mg._graph_in_memory.cache_clear()
    rebuilt = mg.morphology_graph((2, 2), tmp_path)
    assert np.array_equal(rebuilt.indices, first.indices)


def test_body_ids_are_the_grid_bodies(g22):
    g, _ = g22
    assert all(is_viable(body_from_id(int(i), (2, 2))) for i in g.ids)
