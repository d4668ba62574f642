"""Selection rules of the paper's algorithms, as pure functions over one pool.

Each function sees exactly what the algorithm's selection sees (fitness, age, cell, pool
order) and nothing else, so the optimizers use them to select and the analyses use the same
functions to replay a recorded pool with other fitness values (counterfactual selection).
Fitness is maximised and NaN (a failed evaluation) is treated as -inf.

Three rules:

* ``sweep_select`` — the landscape trainer's AFPO (the authors' ``population.py`` and
  ``algorithms.AFPO.select``): non-strict dominance with ties going to the later pool member,
  whole domination-count levels while they fit, the overflowing level filled at random.
* ``coopt_select`` — the co-optimizers' AFPO (the authors' ``real_evolution.run_afpo``):
  strict-fitness dominance, a deterministic cut of the pool sorted by fitness, then by
  domination count. MIP uses it too; it differs from AFPO only in offspring ages.
* ``map_elites_select`` — in-order insertion into an archive, strict replacement.
"""

from __future__ import annotations

import bisect
import math

import numpy as np


def _as_pool(fitness, age=None) -> tuple[np.ndarray, np.ndarray | None]:
    f = np.asarray(fitness, np.float64).reshape(-1)
    f = np.where(np.isnan(f), -np.inf, f)
    if age is None:
        return f, None
    a = np.asarray(age, np.int64).reshape(-1)
    if a.shape != f.shape:
        raise ValueError(f"fitness and age must have the same length, got {f.shape} and {a.shape}")
    return f, a


def sweep_domination_counts(fitness, age) -> np.ndarray:
    """Domination counts of the landscape trainer's AFPO.

    Member i is dominated by j when f_j >= f_i and age_j <= age_i. When i and j tie exactly
    on both, only the one later in the age-sorted pool (a stable sort, so later in pool order:
    the offspring) dominates the earlier one.

    Args:
        fitness: float (K,), pool order.
        age: int (K,).

    Returns:
        int64 (K,): the number of pool members dominating each member.
    """
    f, a = _as_pool(fitness, age)
    fi, fj, ai, aj = f[:, None], f[None, :], a[:, None], a[None, :]
    tie = (fj == fi) & (aj == ai)
    later = np.arange(len(f))[None, :] > np.arange(len(f))[:, None]
    dominated = (fj >= fi) & (aj <= ai) & (~tie | later)
    return dominated.sum(axis=1).astype(np.int64)


def sweep_order(fitness, age, counts) -> np.ndarray:
    """The pool sorted by domination count, then fitness (descending), then age, then pool order."""
    f, a = _as_pool(fitness, age)
    return np.lexsort((np.arange(len(f)), a, -f, np.asarray(counts))).astype(np.int64)


def _log_rank_bounds(level_size: int) -> list[float]:
    log_size = math.log(level_size)
    return [math.log(i) / log_size for i in range(1, level_size + 1)]


def sweep_select(fitness, age, n_keep: int, rng: np.random.Generator) -> np.ndarray:
    """Survivors of the landscape trainer's AFPO, in the new population's order.

    The pool, sorted by ``sweep_order``, is taken one domination-count level at a time
    (count 0, 1, ...) while a whole level fits. The level that does not fit contributes its
    first member, then members drawn at random without replacement: each draw r ~ U[0, 1)
    picks member i >= 1 of the level when log(i)/log(L) <= r < log(i+1)/log(L) (probability
    log((i+1)/i)/log(L)); a draw that picks a member already taken is repeated.

    Args:
        fitness: float (K,), pool order.
        age: int (K,).
        n_keep: population size, at most K.
        rng: consumed only when a level overflows (one ``rng.random()`` per draw).

    Returns:
        int64 (n_keep,): pool indices of the survivors; index 0 is the fittest.
    """
    f, a = _as_pool(fitness, age)
    if not 0 <= n_keep <= len(f):
        raise ValueError(f"n_keep={n_keep} must lie in [0, {len(f)}]")
    counts = sweep_domination_counts(f, a)
    order = sweep_order(f, a, counts)
    kept: list[int] = []
    sorted_counts = counts[order]
    for level in np.unique(sorted_counts):
        if len(kept) == n_keep:
            break
        members = order[sorted_counts == level].tolist()
        if n_keep - len(kept) >= len(members):
            kept += members
            continue
        kept.append(members[0])
        bounds, taken = _log_rank_bounds(len(members)), set(kept)
        while len(kept) < n_keep:
            i = bisect.bisect_right(bounds, rng.random())  # bounds[i-1] <= r < bounds[i]
            if members[i] not in taken:
                kept.append(members[i])
                taken.add(members[i])
    return np.asarray(kept, np.int64)


def coopt_domination_counts(fitness, age) -> np.ndarray:
    """Domination counts of the co-optimizers' AFPO: j dominates i iff f_i < f_j and age_i >= age_j.

    Equal fitness never dominates. Args and return as ``sweep_domination_counts``.
    """
    f, a = _as_pool(fitness, age)
    dominated = (f[:, None] < f[None, :]) & (a[:, None] >= a[None, :])
    return dominated.sum(axis=1).astype(np.int64)


def coopt_select(fitness, age, n_keep: int) -> np.ndarray:
    """Survivors of the co-optimizers' AFPO (and MIP), in the new population's order.

    The pool is sorted by fitness (descending, stable), then stably by domination count
    (``coopt_domination_counts``), and cut at ``n_keep``. Deterministic: full ties keep pool
    order.

    Args:
        fitness: float (K,), pool order (parents, their offspring in parent order, random).
        age: int (K,), the ages selection sees.
        n_keep: population size, at most K.

    Returns:
        int64 (n_keep,): pool indices of the survivors.
    """
    f, a = _as_pool(fitness, age)
    if not 0 <= n_keep <= len(f):
        raise ValueError(f"n_keep={n_keep} must lie in [0, {len(f)}]")
    counts = coopt_domination_counts(f, a)
    return np.lexsort((np.arange(len(f)), -f, counts))[:n_keep].astype(np.int64)


def map_elites_select(cells, fitness, n_cells: int, n_elites: int = 0) -> np.ndarray:
    """Final occupant of every archive cell after inserting a pool in order.

    The first ``n_elites`` pool members are the archive before insertion (one per occupied
    cell); the rest are inserted in pool order, each entering its cell if the cell is empty
    or if it is strictly fitter than the current occupant, so later members compete with the
    updated occupant.

    Args:
        cells: int (K,) archive cell of each pool member, in [0, n_cells).
        fitness: float (K,).
        n_cells: archive size.
        n_elites: leading pool members that are incumbents.

    Returns:
        int64 (n_cells,): pool index occupying each cell, -1 for empty cells.

    Raises:
        ValueError: if a cell id is out of range or two incumbents share a cell.
    """
    f, _ = _as_pool(fitness)
    c = np.asarray(cells, np.int64).reshape(-1)
    if c.shape != f.shape:
        raise ValueError(f"cells and fitness must have the same length, got {c.shape} and {f.shape}")
    if len(c) and (c.min() < 0 or c.max() >= n_cells):
        raise ValueError(f"cell ids must lie in [0, {n_cells}), got {c.min()}..{c.max()}")
    occupant = np.full(n_cells, -1, np.int64)
    for k in range(n_elites):
        if occupant[c[k]] != -1:
            raise ValueError(f"incumbents {occupant[c[k]]} and {k} share cell {c[k]}")
        occupant[c[k]] = k
    for k in range(n_elites, len(c)):
        current = occupant[c[k]]
        if current == -1 or f[k] > f[current]:
            occupant[c[k]] = k
    return occupant


def selected_mask(survivors: np.ndarray, pool_size: int) -> np.ndarray:
    """bool (pool_size,): whether each pool member is among ``survivors`` (indices, -1 ignored)."""
    mask = np.zeros(pool_size, bool)
    survivors = np.asarray(survivors, np.int64)
    mask[survivors[survivors >= 0]] = True
    return mask


def n_map_elites_cells(n_grid_cells: int, min_active: int = 3) -> int:
    """Cells of the MAP-Elites archive over (actuator voxels, passive voxels) of a grid.

    A body has n_active in [min_active, n_grid_cells] and n_passive in
    [0, n_grid_cells - n_active]: 28 cells for 3x3 (9 cells), 3 for 2x2.
    """
    k = n_grid_cells - min_active + 1
    return max(k, 0) * (max(k, 0) + 1) // 2


def map_elites_cell(n_active, n_passive, n_grid_cells: int, min_active: int = 3) -> np.ndarray:
    """Archive cell id of bodies with these voxel counts, ordered by n_active then n_passive.

    Cell ids run from 0 (min_active actuators, no passive voxel) to
    ``n_map_elites_cells(...) - 1`` (all cells actuators).

    Args:
        n_active: int (n,), actuator voxels (codes 3, 4).
        n_passive: int (n,), passive voxels (codes 1, 2).
        n_grid_cells: R * C.
        min_active: fewest actuators of a viable body.

    Returns:
        int64 (n,).

    Raises:
        ValueError: if a count pair is impossible on the grid.
    """
    a = np.asarray(n_active, np.int64)
    p = np.asarray(n_passive, np.int64)
    bad = (a < min_active) | (a > n_grid_cells) | (p < 0) | (a + p > n_grid_cells)
    if np.any(bad):
        raise ValueError(f"no archive cell for {int(a[bad].flat[0])} actuator and "
                         f"{int(p[bad].flat[0])} passive voxels on a {n_grid_cells}-cell grid")
    before = a - min_active  # columns of smaller n_active, sizes n+1-min_active, n-min_active, ...
    offset = before * (n_grid_cells + 1 - min_active) - before * (before - 1) // 2
    return (offset + p).astype(np.int64)
