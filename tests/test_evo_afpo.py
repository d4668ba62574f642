"""evo.afpo: the ask/tell contract, AFPO's selection and age rules, and batch invariance."""

import dataclasses

import numpy as np
import pytest

from evo.afpo import AFPO, AFPOConfig, pareto_order, train_controllers
from evo.mlp import init_bounds
from voxtaichi.morphology import bodies_from_ids, enumerate_viable

GRID = "2x2"
IDS = enumerate_viable(GRID)[:5]


def linear_toy(bodies, weights, precision="f64", arch="cpu"):
    """Deterministic per-row objective, maximised by moving weights along a body-dependent direction."""
    code = bodies.reshape(len(bodies), -1).astype(np.float64) @ (np.arange(bodies[0].size) + 1.0)
    direction = np.cos(np.arange(weights.shape[1])[None, :] * (0.1 + 0.01 * code[:, None]))
    return {"fitness": np.sum(weights * direction, axis=1) / weights.shape[1],
            "env_steps": np.full(len(weights), 500)}


def test_ask_tell_shapes_and_episode_count():
    cfg = AFPOConfig(pop_size=6, generations=3)
    opt = AFPO(GRID, cfg)
    state = opt.init(IDS, seed=0)
    n_params = opt.dims.n_params
    seen = []
    while not opt.done(state):
        cands, state = opt.ask(state)
        seen.append(cands.weights.shape)
        fitness = np.random.default_rng(len(seen)).normal(size=cands.weights.shape[:2])
        state, metrics = opt.tell(state, cands, fitness)
        assert metrics["best_fitness"].shape == (len(IDS),)
    assert seen == [(5, 6, n_params)] + [(5, 7, n_params)] * 3
    assert sum(s[1] for s in seen) == cfg.episodes_per_morphology == 6 + 3 * 7
    assert AFPOConfig().episodes_per_morphology == 20 + 300 * 21


def test_tell_must_answer_latest_ask():
    opt = AFPO(GRID, AFPOConfig(pop_size=4, generations=2))
    state0 = opt.init(IDS, seed=0)
    cands, state1 = opt.ask(state0)
    good = np.zeros(cands.weights.shape[:2])
    with pytest.raises(ValueError, match="latest ask"):
        opt.tell(state0, cands, good)                      # tell before ask
    cands2, state2 = opt.ask(state1)                        # ask again: cands is stale
    with pytest.raises(ValueError, match="latest ask"):
        opt.tell(state2, cands, good)
    with pytest.raises(ValueError, match="shape"):
        opt.tell(state2, cands2, good[:, :-1])
    with pytest.raises(ValueError, match="shape"):
        opt.tell(state2, cands2, good.reshape(-1))
    state3, _ = opt.tell(state2, cands2, good)
    with pytest.raises(ValueError, match="latest ask"):
        opt.tell(state3, cands2, good)                      # answered twice


def test_ask_is_pure_and_state_is_frozen():
    opt = AFPO(GRID, AFPOConfig(pop_size=4, generations=2))
    state = opt.init(IDS, seed=0)
    a, _ = opt.ask(state)
    b, _ = opt.ask(state)
    np.testing.assert_array_equal(a.weights, b.weights)
    with pytest.raises(ValueError):
        a.weights[0, 0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.generation = 5
    with pytest.raises(ValueError):
        state.rng_state[0, 0] = 0


def test_offspring_are_parents_plus_gaussian_noise_and_newcomers_are_fresh():
    cfg = AFPOConfig(pop_size=20, generations=1, sigma=0.1)
    opt = AFPO("3x3", cfg)
    state = opt.init([93, 94], seed=1)
    cands, state = opt.ask(state)
    state, _ = opt.tell(state, cands, np.arange(40.0).reshape(2, 20))
    cands, state = opt.ask(state)
    noise = cands.weights[:, :20] - state.weights
    assert abs(noise.std() - 0.1) < 0.002 and abs(noise.mean()) < 0.002
    newcomer = cands.weights[:, 20]
    assert np.all(np.abs(newcomer) <= init_bounds(opt.dims))
    assert np.abs(newcomer - state.weights[:, 0]).min() > 0


def test_pareto_order_rules():
    fitness = np.array([[1.0, 2.0, 3.0, np.nan, 3.0]])
    age = np.array([[0, 5, 1, 0, 1]])
    # idx1 is dominated by idx2 and idx4 (fitter and younger); idx2/idx4 tie exactly -> position
    np.testing.assert_array_equal(pareto_order(fitness, age)[0], [2, 4, 0, 1, 3])
    # fitness breaks ties within a rank: both rank 0, the fitter first even though older
    np.testing.assert_array_equal(pareto_order(np.array([[1.0, 2.0]]), np.array([[0, 3]]))[0], [1, 0])


def test_ages_follow_the_documented_rules():
    cfg = AFPOConfig(pop_size=4, generations=3)
    opt = AFPO(GRID, cfg)
    state = opt.init(IDS[:1], seed=0)
    cands, state = opt.ask(state)
    state, _ = opt.tell(state, cands, np.array([[0.0, 1.0, 2.0, 3.0]]))
    np.testing.assert_array_equal(state.age, 1)            # initial controllers: 0, +1
    np.testing.assert_array_equal(state.fitness, [[3.0, 2.0, 1.0, 0.0]])  # stored best first
    cands, state = opt.ask(state)
    # offspring (age 1, inherited) are dominated by their parents; the newcomer (age 0) is
    # strictly youngest, so it has rank 0 and survives despite the worst fitness
    state, _ = opt.tell(state, cands, np.array([[-1.0, -1.0, -1.0, -1.0, -100.0]]))
    np.testing.assert_array_equal(state.fitness, [[3.0, -100.0, 2.0, 1.0]])
    np.testing.assert_array_equal(state.age, [[2, 1, 2, 2]])
    assert -100.0 in state.fitness[0]


def test_nan_fitness_is_never_selected_or_best():
    cfg = AFPOConfig(pop_size=4, generations=5)
    opt = AFPO(GRID, cfg)
    state = opt.init(IDS[:2], seed=0)
    rng = np.random.default_rng(0)
    while not opt.done(state):
        cands, state = opt.ask(state)
        fitness = rng.normal(size=cands.weights.shape[:2])
        fitness[:, ::2] = np.nan
        state, metrics = opt.tell(state, cands, fitness)
        assert np.isfinite(metrics["best_fitness"]).all()
        if state.generation > 1:
            assert np.isfinite(state.fitness).all()


def test_afpo_improves_a_toy_objective():
    bodies = bodies_from_ids(IDS, GRID)
    result = train_controllers(bodies, IDS, linear_toy, seed=0, config=AFPOConfig(generations=40))
    history = result.fitness_per_generation
    assert history.shape == (len(IDS), 40)
    assert np.all(np.diff(history, axis=1) >= 0)            # best-so-far never decreases
    assert np.all(history[:, -1] > history[:, 0] + 0.01)   # ~0.002 noise scale; clear progress
    np.testing.assert_array_equal(result.best_fitness, history[:, -1])
    assert result.n_episodes == len(IDS) * (20 + 40 * 21)
    assert result.env_steps == 500 * result.n_episodes


def test_results_ignore_batch_neighbours_and_reproduce_on_reevaluation():
    bodies = bodies_from_ids(IDS, GRID)
    cfg = AFPOConfig(pop_size=5, generations=6)
    together = train_controllers(bodies, IDS, linear_toy, seed=3, config=cfg)
    for m in (0, 3):
        alone = train_controllers(bodies[m:m + 1], IDS[m:m + 1], linear_toy, seed=3, config=cfg)
        np.testing.assert_array_equal(alone.best_weights[0], together.best_weights[m])
        np.testing.assert_array_equal(alone.fitness_per_generation[0],
                                      together.fitness_per_generation[m])
    again = linear_toy(bodies, together.best_weights)["fitness"]
    np.testing.assert_array_equal(again, together.best_fitness)
    other_seed = train_controllers(bodies, IDS, linear_toy, seed=4, config=cfg)
    assert not np.array_equal(other_seed.best_weights, together.best_weights)


def test_evaluator_length_mismatch_raises():
    def short(bodies, weights, **_):
        return {"fitness": np.zeros(len(weights) - 1)}

    with pytest.raises(ValueError, match="evaluator returned"):
        train_controllers(bodies_from_ids(IDS, GRID), IDS, short, seed=0,
                          config=AFPOConfig(pop_size=2, generations=1))
