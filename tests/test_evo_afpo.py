"""evo.trainers.afpo: the ask/tell contract, the paper's generation count, age and selection timing, batch invariance."""

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from evo.mlp import HIDDEN_DIM, body_init_bounds
from evo.optimizer import AskTellError
from evo.rng import unpack_rng
from evo.trainers.afpo import AFPO, AFPOConfig, train_controllers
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
    # generations counts the initial population: 3 = initial + 2 rounds of offspring
    assert seen == [(5, 6, n_params)] + [(5, 7, n_params)] * 2
    assert sum(s[1] for s in seen) == cfg.episodes_per_morphology == 6 + 2 * 7
    assert AFPOConfig().episodes_per_morphology == 20 + 299 * 21 == 6299


def test_tell_must_answer_latest_ask():
    opt = AFPO(GRID, AFPOConfig(pop_size=4, generations=2))
    state0 = opt.init(IDS, seed=0)
    cands, state1 = opt.ask(state0)
    good = np.zeros(cands.weights.shape[:2])
    with pytest.raises(AskTellError, match="latest ask"):
        opt.tell(state0, cands, good)                      # tell before ask
    with pytest.raises(AskTellError, match="not been told"):
        opt.ask(state1)                                     # ask again before the tell
    told, _ = opt.tell(state1, cands, good)
    cands2, state2 = opt.ask(told)                          # cands is stale now
    good2 = np.zeros(cands2.weights.shape[:2])
    with pytest.raises(AskTellError, match="latest ask"):
        opt.tell(state2, cands, good)
    with pytest.raises(AskTellError, match="shape"):
        opt.tell(state2, cands2, good2[:, :-1])
    with pytest.raises(AskTellError, match="shape"):
        opt.tell(state2, cands2, good2.reshape(-1))
    state3, _ = opt.tell(state2, cands2, good2)
    with pytest.raises(AskTellError, match="latest ask"):
        opt.tell(state3, cands2, good2)                     # answered twice
    with pytest.raises(AskTellError, match="done"):
        opt.ask(state3)                                     # both generations told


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


def test_offspring_mutate_only_the_bodys_own_network_and_newcomers_use_its_fan_in():
    cfg = AFPOConfig(pop_size=20, generations=2, sigma=0.1)
    opt = AFPO("3x3", cfg)
    ids = [93, 1462953]  # 93: three actuators in the bottom row; 1462953: a 7-voxel walker
    state = opt.init(ids, seed=1)
    cands, state = opt.ask(state)
    bounds = np.array([body_init_bounds(b) for b in bodies_from_ids(ids, "3x3")])
    used = bounds > 0
    # nn.Linear's init on the body's own network (evo.mlp.body_init_bounds): W1 and b1
    # U(-1/sqrt(fan_in), 1/sqrt(fan_in)) with fan_in = 2 + 2 * points, W2 and b2
    # U(-1/sqrt(hidden), 1/sqrt(hidden)) on the actuators' outputs, every other weight 0.
    # 93: 3 voxels in a row, 8 points, 3 actuators; 1462953: 16 points, 7 actuators.
    for m, (points, actuators) in enumerate([(8, 3), (16, 7)]):
        fan_in = 2 + 2 * points
        layers = {1 / math.sqrt(fan_in): HIDDEN_DIM * (fan_in + 1),         # W1 and b1
                  1 / math.sqrt(HIDDEN_DIM): actuators * (HIDDEN_DIM + 1)}  # W2 and b2
        values, counts = np.unique(bounds[m][used[m]], return_counts=True)
        np.testing.assert_allclose(values, sorted(layers), rtol=1e-12)
        assert [layers[k] for k in sorted(layers)] == counts.tolist()
        for bound in values:                                  # 20 draws of each layer's weights
            w = cands.weights[m][:, bounds[m] == bound].reshape(-1)
            assert -bound <= w.min() < -0.97 * bound and 0.97 * bound < w.max() <= bound
            assert abs(w.mean()) < 4 * bound / math.sqrt(3 * len(w))           # 4 standard errors
            assert abs(w.std() / (bound / math.sqrt(3)) - 1) < 0.05          # U(-b, b): std b/sqrt(3)
            assert stats.kstest(w, stats.uniform(-bound, 2 * bound).cdf).pvalue > 1e-3
    assert np.all(cands.weights[~np.broadcast_to(used[:, None], cands.weights.shape)] == 0)
    state, _ = opt.tell(state, cands, np.arange(40.0).reshape(2, 20))
    cands, state = opt.ask(state)
    noise = cands.weights[:, :20] - state.weights
    mask = np.broadcast_to(used[:, None], noise.shape)
    assert abs(noise[mask].std() - 0.1) < 0.002 and abs(noise[mask].mean()) < 0.002
    assert np.all(noise[~mask] == 0)                       # weights outside stay exactly 0
    newcomer = cands.weights[:, 20]
    assert np.all(np.abs(newcomer) <= bounds) and np.all(newcomer[~used] == 0)
    assert np.abs(newcomer - state.weights[:, 0])[used].min() > 0


def test_initial_population_is_sorted_not_aged_and_ages_grow_after_selection():
    opt = AFPO(GRID, AFPOConfig(pop_size=4, generations=3))
    state = opt.init(IDS[:1], seed=0)
    cands, state = opt.ask(state)
    state, _ = opt.tell(state, cands, np.array([[0.0, 1.0, 2.0, 3.0]]))
    np.testing.assert_array_equal(state.age, 0)            # sorted, not aged
    np.testing.assert_array_equal(state.fitness, [[3.0, 2.0, 1.0, 0.0]])
    cands, state = opt.ask(state)
    # all nine have age 0: a chain by fitness; the offspring tie exactly and the later of
    # tied members dominates the earlier; the newcomer is last. No level overflows.
    state, _ = opt.tell(state, cands, np.array([[-1.0, -1.0, -1.0, -1.0, -100.0]]))
    np.testing.assert_array_equal(state.fitness, [[3.0, 2.0, 1.0, 0.0]])
    np.testing.assert_array_equal(state.age, 1)            # aged after selection
    cands, state = opt.ask(state)
    # offspring inherit age 1, the newcomer has age 0: it dominates nobody and nobody
    # dominates it, so it survives on level 0 next to the fittest offspring
    state, _ = opt.tell(state, cands, np.array([[5.0, -1.0, -1.0, -1.0, -100.0]]))
    np.testing.assert_array_equal(state.fitness, [[5.0, -100.0, 3.0, 2.0]])
    np.testing.assert_array_equal(state.age, [[2, 1, 2, 2]])
    assert opt.done(state)


def test_overflowing_level_is_filled_from_the_morphologys_own_stream():
    """Population 2, fitness chosen so that generation 3 has three undominated members.

    Generation 0: [3, 2]. 1: the offspring score -100, the newcomer 5: all have age 0, so the
    two fittest survive, [5, 3], aged to 1. 2: offspring -100, newcomer 0.5 (age 0): 5 and the
    newcomer are undominated and fill the population, [5, 0.5] with ages [2, 1]. 3: offspring
    -100, newcomer 0.25 (age 0): 5 (age 2), 0.5 (age 1) and 0.25 (age 0) dominate each other
    nowhere, a level of 3 for 2 places. Its first member by fitness, 5, survives; one draw
    r ~ U[0, 1) from the morphology's stream picks member 1 (0.5) when r < log 2 / log 3,
    else member 2 (0.25)."""
    opt = AFPO(GRID, AFPOConfig(pop_size=2, generations=4))
    state = opt.init(IDS, seed=0)
    n = len(IDS)
    for fitness, survivors, ages in [([3.0, 2.0], [3.0, 2.0], [0, 0]),
                                     ([-100.0, -100.0, 5.0], [5.0, 3.0], [1, 1]),
                                     ([-100.0, -100.0, 0.5], [5.0, 0.5], [2, 1])]:
        cands, state = opt.ask(state)
        state, _ = opt.tell(state, cands, np.tile(fitness, (n, 1)))
        np.testing.assert_array_equal(state.fitness, np.tile(survivors, (n, 1)))
        np.testing.assert_array_equal(state.age, np.tile(ages, (n, 1)))
    cands, state = opt.ask(state)
    draws = [unpack_rng(state.rng_state[m]).random() for m in range(n)]   # each body's next draw
    state, _ = opt.tell(state, cands, np.tile([-100.0, -100.0, 0.25], (n, 1)))
    second = [0.5 if r < math.log(2) / math.log(3) else 0.25 for r in draws]
    np.testing.assert_array_equal(state.fitness, np.column_stack([np.full(n, 5.0), second]))
    ages = [2 if f == 0.5 else 1 for f in second]
    np.testing.assert_array_equal(state.age, np.column_stack([np.full(n, 3), ages]))
    assert len(set(second)) == 2        # the bodies' own streams drew differently
    assert opt.done(state)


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
        assert np.isfinite(state.fitness[:, 0]).all()     # NaN counts as -inf: never first


def test_afpo_improves_a_toy_objective():
    bodies = bodies_from_ids(IDS, GRID)
    result = train_controllers(bodies, IDS, linear_toy, seed=0, config=AFPOConfig(generations=40))
    history = result.fitness_per_generation
    assert history.shape == (len(IDS), 40)
    assert np.all(np.diff(history, axis=1) >= 0)            # best-so-far never decreases
    assert np.all(history[:, -1] > history[:, 0] + 0.01)   # ~0.002 noise scale; clear progress
    np.testing.assert_array_equal(result.best_fitness, history[:, -1])
    assert result.n_episodes == len(IDS) * (20 + 39 * 21)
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


@pytest.mark.parametrize("trainer", ["afpo", "pgpe"])
def test_a_run_restarted_from_any_checkpoint_ends_as_if_never_stopped(tmp_path, trainer):
    from evo import store
    from evo.trainers.es import ESConfig

    cfg = (AFPOConfig(pop_size=5, generations=6) if trainer == "afpo"
           else ESConfig(pop_size=4, generations=6))
    bodies = bodies_from_ids(IDS, GRID)
    saved = []
    whole = train_controllers(bodies, IDS, linear_toy, seed=2, config=cfg, checkpoint_seconds=0,
                              checkpoint=lambda arrays: saved.append(dict(arrays)))
    assert len(saved) == cfg.generations - 1                  # after every tell but the last
    for k, arrays in enumerate(saved):
        store.save_arrays(tmp_path / "c.npz", arrays)         # through the file: no pickles
        calls = []
        counting = lambda b, w, **kw: calls.append(1) or linear_toy(b, w, **kw)  # noqa: E731
        again = train_controllers(bodies, IDS, counting, seed=2, config=cfg,
                                  resume=store.load_arrays(tmp_path / "c.npz"))
        assert len(calls) == cfg.generations - 1 - k          # only the generations left
        for field in ("best_fitness", "fitness_per_generation", "best_weights"):
            np.testing.assert_array_equal(getattr(again, field), getattr(whole, field))
        assert (again.n_episodes, again.env_steps) == (whole.n_episodes, whole.env_steps)
    with pytest.raises(ValueError, match="other morphologies"):
        train_controllers(bodies[:2], IDS[:2], linear_toy, seed=2, config=cfg, resume=saved[0])
    with pytest.raises(ValueError, match="other morphologies or another seed"):
        train_controllers(bodies, IDS, linear_toy, seed=3, config=cfg, resume=saved[0])
