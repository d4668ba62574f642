"""Selection rules on hand-made pools, and against a literal object-by-object transcription."""

import math

import numpy as np
import pytest

from evo import selection


# --- a literal transcription of the authors' list-of-objects selection (the reference) -------

class _Ind:
    def __init__(self, uid, fitness, age):
        self.uid, self.fitness, self.age = uid, fitness, age
        self.dominated_by, self.level = [], 0


def _reference_sweep_select(fitness, age, n_keep, uniform):
    pool = [_Ind(i, float(f), int(a)) for i, (f, a) in enumerate(zip(fitness, age))]
    pool.sort(key=lambda p: p.age)
    for ind in pool:
        for other in pool:
            if other.uid != ind.uid:
                wins = [ind.fitness > other.fitness, ind.age < other.age]
                if not any(wins) and ind.uid not in other.dominated_by:
                    ind.dominated_by.append(other.uid)
        ind.level = len(ind.dominated_by)
    pool.sort(key=lambda p: p.age)
    pool.sort(key=lambda p: p.fitness, reverse=True)
    pool.sort(key=lambda p: p.level)
    new, level = [], 0
    while len(new) < n_keep:
        this = [p for p in pool if len(p.dominated_by) == level]
        if this:
            if n_keep - len(new) >= len(this):
                new += this
            else:
                new.append(this[0])
                while len(new) < n_keep:
                    r = uniform()
                    log_len = math.log(len(this))
                    for i in range(1, len(this)):
                        if math.log(i) / log_len <= r < math.log(i + 1) / log_len and this[i] not in new:
                            new.append(this[i])
        level += 1
    return [p.uid for p in new]


def _reference_coopt_select(fitness, age, n_keep):
    pool = list(range(len(fitness)))
    f = [-math.inf if math.isnan(x) else x for x in fitness]
    counts = [sum(f[i] < f[j] and age[i] >= age[j] for j in pool) for i in pool]
    pool.sort(key=lambda i: f[i], reverse=True)
    pool.sort(key=lambda i: counts[i])
    return pool[:n_keep]


def _random_pool(rng, size, ties):
    fitness = rng.normal(-4, 1, size)
    age = rng.integers(0, 6, size)
    if ties:  # exact ties on fitness, on age, and on both
        fitness = np.round(fitness * 2) / 2
        fitness[rng.integers(0, size, 4)] = fitness[0]
        age[rng.integers(0, size, 4)] = age[0]
    return fitness, age


@pytest.mark.parametrize("ties", [False, True])
def test_sweep_select_equals_reference_transcription(ties):
    rng = np.random.default_rng(5)
    for trial in range(300):
        fitness, age = _random_pool(rng, int(rng.integers(2, 42)), ties)
        n_keep = int(rng.integers(1, len(fitness) + 1))
        ours_rng = np.random.default_rng(trial)
        ref_rng = np.random.default_rng(trial)  # the same uniform stream, draw for draw
        ours = selection.sweep_select(fitness, age, n_keep, ours_rng)
        ref = _reference_sweep_select(fitness, age, n_keep, ref_rng.random)
        assert ours.tolist() == ref
        assert ours_rng.random() == ref_rng.random()  # same number of draws consumed


@pytest.mark.parametrize("ties", [False, True])
def test_coopt_select_equals_reference_transcription(ties):
    rng = np.random.default_rng(6)
    for _ in range(300):
        fitness, age = _random_pool(rng, int(rng.integers(2, 42)), ties)
        if ties:
            fitness[rng.integers(0, len(fitness))] = np.nan
        n_keep = int(rng.integers(1, len(fitness) + 1))
        assert selection.coopt_select(fitness, age, n_keep).tolist() == \
            _reference_coopt_select(fitness.tolist(), age.tolist(), n_keep)


def test_sweep_exact_tie_goes_to_later_member():
    # a parent (slot 0) and its offspring (slot 1) with the same fitness and age
    counts = selection.sweep_domination_counts([1.0, 1.0, 0.0], [2, 2, 0])
    assert counts.tolist() == [1, 0, 0]
    # keep one of the two tied members: the offspring wins
    assert selection.sweep_select([1.0, 1.0], [2, 2], 1, np.random.default_rng(0)).tolist() == [1]


def test_sweep_dominance_is_non_strict_on_each_objective():
    # equal fitness, younger dominates; equal age, fitter dominates
    assert selection.sweep_domination_counts([1.0, 1.0], [3, 1]).tolist() == [1, 0]
    assert selection.sweep_domination_counts([1.0, 2.0], [1, 1]).tolist() == [1, 0]
    # the co-optimizers' rule: equal fitness never dominates
    assert selection.coopt_domination_counts([1.0, 1.0], [3, 1]).tolist() == [0, 0]
    assert selection.coopt_domination_counts([1.0, 2.0], [1, 1]).tolist() == [1, 0]


def test_sweep_select_fills_whole_levels_then_samples_the_overflowing_one():
    # a chain: each member is dominated by every fitter member that is not older
    fitness = [5.0, 4.0, 4.0, 1.0, 0.9, 0.8, 0.7]
    age = [0, 1, 2, 3, 3, 3, 3]
    assert selection.sweep_domination_counts(fitness, age).tolist() == [0, 1, 2, 3, 4, 5, 6]
    assert selection.sweep_select(fitness, age, 3, _FixedRng(iter([]))).tolist() == [0, 1, 2]
    # four non-dominated members (fitter ones are older) and one dominated by member 3
    fitness, age = [4.0, 3.0, 2.0, 1.0, 0.5], [3, 2, 1, 0, 0]
    counts = selection.sweep_domination_counts(fitness, age)
    assert counts.tolist() == [0, 0, 0, 0, 1]
    # level 0 overflows n_keep=3: member 0, then draws; L=4 bounds are 0, 0.5, 0.79, 1
    draws = iter([0.0, 0.99])  # 0.0 -> member 1; 0.99 -> member 3
    survivors = selection.sweep_select(fitness, age, 3, _FixedRng(draws))
    assert survivors.tolist() == [0, 1, 3]
    # 0.2 draws member 1 again: the draw is repeated; 0.6 -> member 2
    survivors = selection.sweep_select(fitness, age, 3, _FixedRng(iter([0.1, 0.2, 0.6])))
    assert survivors.tolist() == [0, 1, 2]


class _FixedRng:
    def __init__(self, values):
        self.values = values

    def random(self):
        return next(self.values)


def test_sweep_level_probabilities_are_log_rank():
    rng = np.random.default_rng(0)
    fitness, age = np.arange(8.0), np.arange(8)  # fitter members are older: one level of 8
    hits = np.zeros(8)
    for _ in range(4000):
        hits[selection.sweep_select(fitness, age, 2, rng)[1]] += 1
    order = selection.sweep_order(fitness, age, np.zeros(8, np.int64))
    expected = np.array([math.log((i + 1) / i) / math.log(8) for i in range(1, 8)])
    observed = hits[order[1:]] / 4000
    assert np.max(np.abs(observed - expected)) < 0.03
    assert hits[order[0]] == 0  # the first member is taken before the draws


def test_coopt_select_sorts_by_count_then_fitness_and_keeps_pool_order_on_ties():
    fitness = [1.0, 3.0, 3.0, 2.0, np.nan]
    age = [0, 5, 5, 1, 0]
    # only the NaN (= -inf, age 0) is dominated: by member 0, fitter and not older
    assert selection.coopt_domination_counts(fitness, age).tolist() == [0, 0, 0, 0, 1]
    assert selection.coopt_select(fitness, age, 5).tolist() == [1, 2, 3, 0, 4]
    assert selection.coopt_select(fitness, age, 2).tolist() == [1, 2]


def test_map_elites_strict_replacement_in_insertion_order():
    # incumbents: slot 0 in cell 2 (f=1), slot 1 in cell 0 (f=5)
    cells = [2, 0, 2, 2, 0, 1, 1]
    fitness = [1.0, 5.0, 1.0, 3.0, 6.0, -1.0, 2.0]
    occupant = selection.map_elites_select(cells, fitness, n_cells=4, n_elites=2)
    # slot 2 ties the incumbent (not strictly fitter): rejected; slot 3 replaces; slot 4 replaces
    # cell 0; slot 5 fills the empty cell 1 and slot 6 then beats it
    assert occupant.tolist() == [4, 6, 3, -1]
    mask = selection.selected_mask(occupant, len(cells))
    assert mask.tolist() == [False, False, False, True, True, False, True]
    with pytest.raises(ValueError, match="share cell"):
        selection.map_elites_select([1, 1], [0.0, 1.0], 3, n_elites=2)
    with pytest.raises(ValueError, match="cell ids"):
        selection.map_elites_select([3], [0.0], 3)


def test_bad_pools_raise():
    with pytest.raises(ValueError, match="same length"):
        selection.coopt_select([1.0, 2.0], [1], 1)
    with pytest.raises(ValueError, match="n_keep"):
        selection.sweep_select([1.0], [0], 2, np.random.default_rng(0))
