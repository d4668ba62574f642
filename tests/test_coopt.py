"""evo.coopt.algorithms: configuration, variation operators, the co-optimizers' ask/tell and selection rules."""

import dataclasses

import numpy as np
import pytest

from evo import mlp
from evo.coopt.algorithms import (ALGORITHMS, LANDSCAPE, MIP, SIMULATED, AgeFitnessPareto,
                       CooptConfig, CooptConfigError, CooptState, MapElites, algorithm_spec,
                       body_choices, body_mutations, brain_mutations, make_offspring,
                       make_optimizer, random_individuals)
from evo.optimizer import AskTellError, Candidates
from evo.population import BODY, BRAIN, INITIAL, MUTATIONS, RANDOM, Population
from evo.selection import map_elites_cell
from voxtaichi.mlp import mlp_dims
from voxtaichi.morphology import (bodies_from_ids, count_materials, enumerate_viable, is_viable,
                                  neighbours)

VIABLE_2X2 = enumerate_viable("2x2")
BODY_2X2 = int(VIABLE_2X2[7])


def config(algorithm="afpo", **overrides):
    base = dict(grid="2x2", n_runs=2, generations=3, pop_size=4)
    if algorithm == "control-only":
        base["morphology"] = BODY_2X2
    if algorithm == "morph-only":
        base["landscape"] = "unused-by-the-optimizer"
    return CooptConfig(algorithm, **{**base, **overrides})


def population(body_ids, weights=None, age=None, fitness=None, first_uid=100):
    n = len(body_ids)
    return Population(uid=first_uid + np.arange(n), parent_uid=np.full(n, -1), body_id=body_ids,
                      weights=np.zeros((n, 3)) if weights is None else weights,
                      age=np.zeros(n) if age is None else age, mutation=np.full(n, INITIAL),
                      fitness=np.full(n, np.nan) if fitness is None else fitness,
                      cell=np.full(n, -1))


# --- configuration ------------------------------------------------------------------------------

def test_defaults_are_the_papers():
    for algorithm in ("afpo", "mip", "map-elites"):
        c = CooptConfig(algorithm)
        assert (c.pop_size, c.generations, len(c.runs), c.p_body, c.sigma, c.random_injection,
                c.grid) == (20, 10_000, 100, 0.5, 0.1, 1, "3x3")
    assert CooptConfig("map-elites").n_cells == 28 and config("map-elites").n_cells == 3
    m = CooptConfig("morph-only", landscape="x")
    assert (m.pop_size, m.generations, len(m.runs), m.p_body, m.n_params) == (10, 1_000, 100, 1.0, 0)
    c = CooptConfig("control-only", morphology=BODY_2X2, grid="2x2")
    assert (c.pop_size, c.generations, len(c.runs), c.p_body, c.n_params) == (10, 10_000, 10, 0.0, 804)
    assert CooptConfig("afpo").n_params == 1417
    assert config(n_runs=None, run_ids=(7, 3)).runs == (3, 7)


@pytest.mark.parametrize("kwargs, message", [
    (dict(algorithm="cma-es"), "unknown algorithm"),
    (dict(n_runs=0), "--runs must be >= 1"),
    (dict(run_ids=(1, 1)), "distinct"),
    (dict(n_runs=3, run_ids=(1,)), "not both"),
    (dict(generations=0), "--generations must be >= 1"),
    (dict(pop_size=0), "--pop"),
    (dict(grid="6x6"), "--grid"),
    (dict(precision="f16"), "--precision"),
    (dict(arch="tpu"), "--arch"),
    (dict(checkpoint_every=0), "--checkpoint-every"),
    (dict(random_injection=-1), "--random-injection"),
    (dict(morphology=5), "control-only only"),
    (dict(algorithm="control-only"), "needs --morphology"),
    (dict(algorithm="control-only", morphology=1), "not a viable body"),
    (dict(algorithm="control-only", morphology=5**4), "--morphology"),
    (dict(algorithm="morph-only"), "needs --landscape"),
    (dict(landscape="dir"), "morph-only only"),
    (dict(algorithm="morph-only", landscape="d", p_body=0.5), "fixes the body-mutation"),
])
def test_bad_options_raise_one_clear_error(kwargs, message):
    base = dict(algorithm="afpo", grid="2x2", n_runs=None if "run_ids" in kwargs else 2)
    with pytest.raises(CooptConfigError, match=message):
        CooptConfig(**{**base, **kwargs})


# --- variation ----------------------------------------------------------------------------------

@pytest.mark.parametrize("grid", ["2x2", "3x3"])
def test_body_mutation_is_a_uniform_viable_one_cell_neighbour(grid):
    rng = np.random.default_rng(0)
    viable = enumerate_viable(grid)
    parents = viable[rng.integers(0, len(viable), 300)]
    children = body_mutations(parents, grid, rng)
    a, b = bodies_from_ids(parents, grid), bodies_from_ids(children, grid)
    assert np.all((a != b).sum(axis=(1, 2)) == 1) and is_viable(b).all()
    # uniform over the neighbours of one body
    nbrs = neighbours([parents[0]], grid)[1]
    draws = body_mutations(np.full(200 * len(nbrs), parents[0]), grid, rng)
    counts = np.array([(draws == n).sum() for n in nbrs])
    assert counts.sum() == len(draws) and counts.min() > 120 and counts.max() < 280


def test_brain_mutation_adds_n_0_sigma2_to_every_weight():
    rng = np.random.default_rng(1)
    weights = mlp.init_weights(rng, 50, "3x3")
    noise = brain_mutations(weights, 0.1, rng) - weights
    assert np.all(noise != 0)
    assert abs(noise.mean()) < 0.002 and abs(noise.std() - 0.1) < 0.002


@pytest.mark.parametrize("body_age_zero", [False, True])
def test_offspring_one_per_parent_body_or_brain(body_age_zero):
    rng = np.random.default_rng(2)
    n = 400
    parents = population(VIABLE_2X2[rng.integers(0, len(VIABLE_2X2), n)],
                         weights=mlp.init_weights(rng, n, "2x2"), age=rng.integers(1, 9, n))
    kids = make_offspring(parents, rng, grid="2x2", p_body=0.5, sigma=0.1, first_uid=1000,
                          body_age_zero=body_age_zero)
    body, brain = kids.mutation == BODY, kids.mutation == BRAIN
    assert np.all(body | brain) and 160 < body.sum() < 240
    np.testing.assert_array_equal(kids.uid, 1000 + np.arange(n))
    np.testing.assert_array_equal(kids.parent_uid, parents.uid)
    np.testing.assert_array_equal(kids.weights[body], parents.weights[body])    # inherited as is
    assert np.all(kids.body_id[body] != parents.body_id[body])
    np.testing.assert_array_equal(kids.body_id[brain], parents.body_id[brain])
    assert np.all(kids.weights[brain] != parents.weights[brain])
    np.testing.assert_array_equal(kids.age[brain], parents.age[brain])
    np.testing.assert_array_equal(kids.age[body], 0 if body_age_zero else parents.age[body])
    assert np.isnan(kids.fitness).all()


def test_random_individuals_are_viable_with_fresh_controllers():
    rng = np.random.default_rng(3)
    new = random_individuals(500, rng, body_choices=VIABLE_2X2, grid="2x2", n_params=804,
                             first_uid=5, mutation=RANDOM)
    assert is_viable(bodies_from_ids(new.body_id, "2x2")).all()
    assert len(np.unique(new.body_id)) > 90                      # uniform over 112 bodies
    bound = mlp.init_bounds(mlp_dims("2x2"))
    assert np.all(np.abs(new.weights) <= bound) and np.all(new.parent_uid == -1)
    assert np.all(new.age == 0) and np.all(new.mutation == RANDOM)


# --- ask / tell ---------------------------------------------------------------------------------

def _step(opt, state, fitness_of=lambda cands: np.arange(len(cands), dtype=float)):
    cands, state = opt.ask(state)
    return opt.tell(state, cands, fitness_of(cands))


def test_a_finished_run_counts_the_initial_population_and_stays_frozen():
    opt = make_optimizer(config("map-elites"))
    told, metrics = _step(opt, opt.init(0))
    while not opt.done(told):
        told, metrics = _step(opt, told)
    assert told.generation == 3 and metrics["generation"] == 2  # 3 generations: 0, 1, 2
    with pytest.raises(AskTellError, match="done"):
        opt.ask(told)
    with pytest.raises(ValueError):
        told.population.weights[0] = 1.0                        # frozen


@pytest.mark.parametrize("algorithm", ["afpo", "mip"])
def test_ages_grow_before_offspring_inherit_and_mip_resets_body_mutants(algorithm):
    opt = make_optimizer(config(algorithm, pop_size=30))
    state, _ = _step(opt, opt.init(0))
    assert np.all(state.population.age == 0)
    cands, asked = opt.ask(state)
    parents = asked.population
    np.testing.assert_array_equal(parents.age, state.population.age + 1)
    kids = cands.individuals
    offspring, randoms = kids.take(slice(0, 30)), kids.take(slice(30, None))
    body = offspring.mutation == BODY
    assert 0 < body.sum() < 30
    np.testing.assert_array_equal(offspring.age[~body], 1)
    np.testing.assert_array_equal(offspring.age[body], 0 if algorithm == "mip" else 1)
    assert np.all(randoms.mutation == RANDOM) and np.all(randoms.age == 0) and len(randoms) == 1


def _hand_made(opt, parents: Population, kids: Population, run=0, generation=5):
    """A state waiting for a tell of ``kids`` with ``parents`` as its (aged) population."""
    state = CooptState(run=run, generation=generation, population=parents, next_uid=1000,
                       rng_state=opt.init(run).rng_state, ask_id=9)
    cands = dataclasses.replace(Candidates.of(kids), generation=generation, ask_id=9)
    return dataclasses.replace(state, pending=cands), cands


def test_afpo_and_mip_select_by_domination_count_then_fitness_on_a_hand_made_pool():
    # parents (ages grown to 3) of fitness 5, 4, 3; offspring: a brain mutant of fitness 4.5
    # and a body mutant of fitness 1; the random one has fitness 0. Pool size 6, keep 3.
    parents = population(VIABLE_2X2[:3], age=[3, 3, 3], fitness=[5.0, 4.0, 3.0])
    for algorithm, body_age in (("afpo", 3), ("mip", 0)):
        opt = make_optimizer(config(algorithm, pop_size=3))
        kids = Population(uid=[200, 201, 202], parent_uid=[100, 101, -1],
                          body_id=VIABLE_2X2[[0, 9, 4]], weights=np.zeros((3, 3)),
                          age=[3, body_age, 0], mutation=[BRAIN, BODY, RANDOM],
                          fitness=np.full(3, np.nan), cell=[-1, -1, -1])
        state, cands = _hand_made(opt, parents, kids)
        new, m = opt.tell(state, cands, [4.5, 1.0, 0.0])
        # counts: 5->0, 4->2 (5, 4.5), 3->3, 4.5->1; the body mutant 1.0: 4 (afpo: every
        # parent is fitter and no older) or 0 (mip: age 0); the random 0.0: 0 (afpo) or 1 (mip:
        # the age-0 body mutant is fitter). Survivors sorted by count, then fitness.
        expected = [0, 5, 3] if algorithm == "afpo" else [0, 4, 3]
        np.testing.assert_array_equal(np.flatnonzero(m["selected"]), sorted(expected))
        np.testing.assert_array_equal(new.population.uid, m["pool"].uid[expected])
        assert m["best_fitness"] == 5.0 and new.generation == 6


def test_equal_fitness_never_dominates_and_full_ties_keep_pool_order():
    parents = population(VIABLE_2X2[:2], age=[2, 2], fitness=[1.0, 1.0])
    opt = make_optimizer(config("afpo", pop_size=2))
    kids = Population(uid=[200, 201, 202], parent_uid=[100, 101, -1], body_id=VIABLE_2X2[:3],
                      weights=np.zeros((3, 3)), age=[2, 2, 0], mutation=[BRAIN, BRAIN, RANDOM],
                      fitness=np.full(3, np.nan), cell=[-1] * 3)
    state, cands = _hand_made(opt, parents, kids)
    new, m = opt.tell(state, cands, [1.0, 1.0, np.nan])       # NaN counts as -inf
    np.testing.assert_array_equal(new.population.uid, [100, 101])


def test_map_elites_inserts_in_order_with_strict_replacement():
    opt = make_optimizer(config("map-elites"))
    ids = VIABLE_2X2
    cells = opt.cells(ids)
    in_cell = {c: ids[cells == c] for c in range(3)}
    elites = population([in_cell[0][0], in_cell[1][0]], age=[4, 4], fitness=[1.0, 2.0])
    elites = elites.replace(cell=[0, 1])
    kid_bodies = [in_cell[0][1], in_cell[1][1], in_cell[2][0], in_cell[2][1], in_cell[2][2]]
    kids = Population(uid=200 + np.arange(5), parent_uid=[100, 101, 100, 101, -1],
                      body_id=kid_bodies, weights=np.zeros((5, 3)), age=[4, 4, 4, 4, 0],
                      mutation=[BODY, BODY, BODY, BODY, RANDOM], fitness=np.full(5, np.nan),
                      cell=[0, 1, 2, 2, 2])
    state, cands = _hand_made(opt, elites, kids)
    # cell 0: 0.5 < 1 stays; cell 1: equal 2.0 does not replace; cell 2: empty takes 3.0,
    # 3.0 again does not replace it, 3.5 does.
    new, m = opt.tell(state, cands, [0.5, 2.0, 3.0, 3.0, 3.5])
    np.testing.assert_array_equal(new.population.uid, [100, 101, 204])   # cell order
    np.testing.assert_array_equal(m["selected"], [1, 1, 0, 0, 0, 0, 1])
    assert opt.champion(new).uid[0] == 204


def test_map_elites_cells_count_actuator_and_passive_voxels():
    opt = make_optimizer(CooptConfig("map-elites", n_runs=1))
    rng = np.random.default_rng(4)
    ids = enumerate_viable("3x3")[rng.integers(0, 1_305_840, 2000)]
    counts = count_materials(bodies_from_ids(ids, "3x3"))
    np.testing.assert_array_equal(opt.cells(ids), map_elites_cell(counts["n_active"],
                                                                  counts["n_passive"], 9))
    cells = opt.cells(enumerate_viable("3x3"))
    assert sorted(np.unique(cells)) == list(range(28))


def test_treatments_mutate_only_their_part():
    morph = make_optimizer(config("morph-only"))
    state = morph.init(0)
    for _ in range(3):
        state, m = _step(morph, state)
    assert m["pool"].n_params == 0
    assert set(np.asarray(MUTATIONS)[m["pool"].mutation]) <= {"initial", "random", "body"}
    control = make_optimizer(config("control-only"))
    state = control.init(0)
    for _ in range(3):
        state, m = _step(control, state)
    assert np.all(m["pool"].body_id == BODY_2X2)
    assert set(np.asarray(MUTATIONS)[m["pool"].mutation]) <= {"initial", "random", "brain"}


def test_checkpointed_state_continues_identically():
    opt = make_optimizer(config("mip", generations=6))
    state = opt.init(3)
    for _ in range(2):
        state, _ = _step(opt, state)
    restored = opt.init(3).restored(state.to_arrays())
    a, _ = opt.ask(state)
    b, _ = opt.ask(restored)
    for name, value in a.individuals.arrays().items():
        np.testing.assert_array_equal(value, getattr(b.individuals, name))


def test_runs_are_independent_streams_shared_by_the_three_co_optimizers():
    first = {alg: make_optimizer(config(alg)).ask(make_optimizer(config(alg)).init(1))[0]
             for alg in ("afpo", "mip", "map-elites")}
    np.testing.assert_array_equal(first["afpo"].individuals.weights, first["mip"].individuals.weights)
    np.testing.assert_array_equal(first["afpo"].individuals.body_id,
                                  first["map-elites"].individuals.body_id)
    other = make_optimizer(config("afpo")).ask(make_optimizer(config("afpo")).init(2))[0]
    assert not np.array_equal(other.individuals.weights, first["afpo"].individuals.weights)


def test_nan_fitness_is_never_the_champion():
    opt = make_optimizer(config("afpo", pop_size=3))
    state, m = _step(opt, opt.init(0), lambda c: np.array([np.nan, -3.0, np.nan]))
    assert opt.champion(state).fitness[0] == -3.0


# --- the registry -------------------------------------------------------------------------------

def test_each_algorithm_name_has_its_optimizer_defaults_and_fixed_options():
    assert list(ALGORITHMS) == ["afpo", "mip", "map-elites", "morph-only", "control-only"]
    assert {n: (s.pop_size, s.generations, s.n_runs) for n, s in ALGORITHMS.items()} == {"afpo": (20, 10_000, 100), "mip": (20, 10_000, 100),
                        "map-elites": (20, 10_000, 100), "morph-only": (10, 1_000, 100),
                        "control-only": (10, 10_000, 10)}
    kinds = {name: (type(make_optimizer(config(name))), s.fitness, s.p_body, s.fixed_body,
                    s.evolves_brain, s.archive) for name, s in ALGORITHMS.items()}
    assert kinds == {"afpo": (AgeFitnessPareto, SIMULATED, None, False, True, False),
                     "mip": (MIP, SIMULATED, None, False, True, False),
                     "map-elites": (MapElites, SIMULATED, None, False, True, True),
                     "morph-only": (AgeFitnessPareto, LANDSCAPE, 1.0, False, False, False),
                     "control-only": (AgeFitnessPareto, SIMULATED, 0.0, True, True, False)}
    assert MIP.body_age_zero and not AgeFitnessPareto.body_age_zero
    assert all(algorithm_spec(name) is config(name).spec for name in ALGORITHMS)
    with pytest.raises(CooptConfigError, match="unknown algorithm 'cma-es'; choose one of afpo, mip"):
        algorithm_spec("cma-es")


def test_episodes_per_generation_are_one_per_parent_or_elite_plus_the_random_ones():
    assert config("afpo", pop_size=4, random_injection=2).episodes_per_generation == 6
    assert config("map-elites", pop_size=7).episodes_per_generation == 3 + 1   # 3 cells on 2x2
    assert CooptConfig("map-elites").episodes_per_generation == 28 + 1
    assert CooptConfig("afpo").episodes_per_generation == 21


def test_body_choices_are_every_viable_body_or_the_fixed_one():
    np.testing.assert_array_equal(body_choices(config("afpo")), VIABLE_2X2)
    np.testing.assert_array_equal(body_choices(config("control-only")), [BODY_2X2])
