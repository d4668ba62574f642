"""The morphology graph of a grid: viable bodies joined by one-cell edits, local maxima and BFS distances.

Nodes are the viable bodies of a grid (``voxtaichi.morphology.enumerate_viable``, sorted by id);
an edge joins two bodies that differ in exactly one cell (``voxtaichi.morphology.neighbours``:
both ends are viable, so the graph is undirected and stored as a symmetric CSR). The build is
vectorised (about 4 s and 0.8 GB for the 1,305,840 bodies and 41,786,256 directed edges of 3x3)
and cached in memory per grid, and on disk when a cache directory is given.

Fitness arrays given to the functions here are float (N,) in node order; NaN counts as -inf.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evo import store
from voxtaichi import runtime
from voxtaichi.morphology import enumerate_viable, grid_shape, neighbours

CACHE_ENV = runtime.CACHE_ENV
_CACHE_VERSION = 1


@dataclass(frozen=True)
class MorphologyGraph:
    """A grid's viable bodies and their one-cell edits, as CSR.

    Attributes:
        grid: (rows, cols).
        ids: int64 (N,) morphology ids, ascending; node i is body ids[i].
        indptr: int64 (N+1,); node i's neighbours are indices[indptr[i]:indptr[i+1]].
        indices: int32 (E,) neighbour node indices (E directed edges, each edge twice).
    """

    grid: tuple[int, int]
    ids: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray

    @property
    def n_nodes(self) -> int:
        return len(self.ids)

    @property
    def n_edges(self) -> int:
        """Directed edges (twice the undirected count)."""
        return len(self.indices)

    def degree(self) -> np.ndarray:
        return np.diff(self.indptr)

    def index_of(self, body_ids) -> np.ndarray:
        """Node indices int64 of morphology ids.

        Raises:
            ValueError: if an id is not a viable body of the grid.
        """
        body_ids = np.asarray(body_ids, np.int64).reshape(-1)
        pos = np.searchsorted(self.ids, body_ids)
        pos = np.minimum(pos, len(self.ids) - 1)
        bad = self.ids[pos] != body_ids
        if bad.any():
            raise ValueError(f"morphology id {int(body_ids[bad][0])} is not a viable "
                             f"{self.grid[0]}x{self.grid[1]} body")
        return pos.astype(np.int64)


def default_cache_dir() -> Path:
    """``$VOXTAICHI_CACHE``, else ``~/.cache/voxtaichi`` (``voxtaichi.runtime.cache_dir``)."""
    return runtime.cache_dir()


def _build(grid: tuple[int, int]) -> MorphologyGraph:
    ids = enumerate_viable(grid)
    indptr, neighbour_ids = neighbours(ids, grid)
    lookup = np.full(5 ** (grid[0] * grid[1]), -1, np.int32)  # id -> node index (7.8 MB for 3x3)
    lookup[ids] = np.arange(len(ids), dtype=np.int32)
    indices = lookup[neighbour_ids]
    del neighbour_ids
    return MorphologyGraph(grid, ids, indptr, indices)


def _cache_path(cache_dir: Path, grid: tuple[int, int]) -> Path:
    return Path(cache_dir) / f"morphology-graph-v{_CACHE_VERSION}-{grid[0]}x{grid[1]}.npz"


def _load_cached(path: Path, grid) -> MorphologyGraph | None:
    """The cached graph, or None (rebuilt and rewritten) if the cache is unreadable or foreign."""
    try:
        data = store.load_arrays(path)
        graph = MorphologyGraph(grid, data["ids"], data["indptr"], data["indices"])
        ok = (graph.ids.dtype == np.int64 and graph.indptr.dtype == np.int64
              and graph.indices.dtype == np.int32 and graph.ids.ndim == graph.indptr.ndim == 1
              and len(graph.indptr) == len(graph.ids) + 1 and graph.indptr[-1] == len(graph.indices))
    except (store.RecordFileError, KeyError, ValueError, TypeError, IndexError):
        return None
    return graph if ok else None


def _save_cached(path: Path, graph: MorphologyGraph) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}.npz")
    try:
        np.savez(tmp, ids=graph.ids, indptr=graph.indptr, indices=graph.indices)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@functools.lru_cache(maxsize=2)
def _graph_in_memory(grid: tuple[int, int], cache_dir: str | None) -> MorphologyGraph:
    if cache_dir is not None:
        path = _cache_path(Path(cache_dir), grid)
        graph = _load_cached(path, grid) if path.exists() else None
        if graph is not None:
            return graph
        graph = _build(grid)
        try:
            _save_cached(path, graph)
        except OSError:
            pass  # an unwritable cache only costs the next build
        return graph
    return _build(grid)


def morphology_graph(grid, cache_dir=None) -> MorphologyGraph:
    """The morphology graph of a grid (cached in memory; on disk under ``cache_dir`` if given).

    Args:
        grid: (R, C) or "RxC".
        cache_dir: directory for the on-disk cache (``default_cache_dir()`` is the usual
            choice), or None for memory only.
    """
    return _graph_in_memory(grid_shape(grid), None if cache_dir is None else str(cache_dir))


def _as_fitness(graph: MorphologyGraph, fitness) -> np.ndarray:
    f = np.asarray(fitness, np.float64).reshape(-1)
    if len(f) != graph.n_nodes:
        raise ValueError(f"fitness has {len(f)} values for a graph of {graph.n_nodes} bodies")
    return np.where(np.isnan(f), -np.inf, f)


def best_neighbour_fitness(graph: MorphologyGraph, fitness) -> np.ndarray:
    """float64 (N,): the highest fitness among each body's neighbours (-inf for none)."""
    f = _as_fitness(graph, fitness)
    best = np.full(graph.n_nodes, -np.inf)
    has = graph.degree() > 0
    if graph.n_edges:
        best[has] = np.maximum.reduceat(f[graph.indices], graph.indptr[:-1][has])
    return best


def local_maxima(graph: MorphologyGraph, fitness) -> np.ndarray:
    """bool (N,): bodies with no strictly fitter neighbour."""
    return ~(best_neighbour_fitness(graph, fitness) > _as_fitness(graph, fitness))


def _gather(graph: MorphologyGraph, frontier: np.ndarray, with_origin: bool):
    """Neighbour node of every edge leaving the frontier (and its source node if asked)."""
    starts = graph.indptr[frontier]
    counts = graph.indptr[frontier + 1] - starts
    first = np.cumsum(counts) - counts
    pos = np.arange(int(counts.sum()), dtype=np.int64) + np.repeat(starts - first, counts)
    return (np.repeat(frontier, counts) if with_origin else None), graph.indices[pos]


def bfs_distances(graph: MorphologyGraph, sources, fitness=None, downhill_only: bool = False) -> np.ndarray:
    """Fewest edges from every body to the nearest source (multi-source breadth-first search).

    Args:
        graph: the morphology graph.
        sources: bool (N,) mask or int node indices.
        fitness: float (N,), needed with ``downhill_only``.
        downhill_only: follow an edge u -> v only if fitness[v] < fitness[u] (strictly); from
            the local maxima this gives every body's fewest strictly uphill moves to one.

    Returns:
        int64 (N,): the distance, -1 where no source is reachable.
    """
    mask = np.asarray(sources)
    src = np.flatnonzero(mask) if mask.dtype == bool else np.unique(mask.astype(np.int64))
    f = _as_fitness(graph, fitness) if downhill_only else None
    dist = np.full(graph.n_nodes, -1, np.int64)
    dist[src] = 0
    frontier, level = src, 0
    while len(frontier):
        origin, nb = _gather(graph, frontier, downhill_only)
        keep = dist[nb] < 0
        if downhill_only:
            keep &= f[nb] < f[origin]
        level += 1
        dist[nb[keep]] = level          # repeated neighbours are written twice, harmlessly
        frontier = np.flatnonzero(dist == level)
    return dist


def uphill_steps(graph: MorphologyGraph, fitness) -> np.ndarray:
    """int64 (N,): fewest strictly uphill one-cell moves from each body to any local maximum.

    0 exactly for local maxima; every body reaches one (fitness rises strictly along the path).
    """
    return bfs_distances(graph, local_maxima(graph, fitness), fitness, downhill_only=True)


def steepest_ascent_steps(graph: MorphologyGraph, fitness, nodes) -> np.ndarray:
    """int64 (len(nodes),): moves of a steepest ascent (to the fittest neighbour, the lowest id
    on ties, while it is strictly fitter) from each node until it stops at a local maximum."""
    f = _as_fitness(graph, fitness)
    out = []
    for node in np.asarray(nodes, np.int64).reshape(-1):
        steps = 0
        while True:
            nb = graph.indices[graph.indptr[node]:graph.indptr[node + 1]]
            if not len(nb) or f[nb].max() <= f[node]:
                break
            node = int(nb[np.argmax(f[nb])])
            steps += 1
        out.append(steps)
    return np.asarray(out, np.int64)
