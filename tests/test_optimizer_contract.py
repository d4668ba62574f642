"""evo.optimizer: the ask/tell contract, checked once over every registered optimizer."""

import dataclasses

import numpy as np
import pytest

from evo import store
from evo.coopt.algorithms import ALGORITHMS, CooptConfig, make_optimizer
from evo.optimizer import AskTellError, Candidates, Optimizer
from evo.trainers.afpo import AFPOConfig
from evo.trainers.es import ESConfig
from voxtaichi.morphology import enumerate_viable

GRID = "2x2"
IDS = enumerate_viable(GRID)[:3]
GENERATIONS = 4


def _coopt(name):
    extra = {"control-only": {"morphology": int(IDS[1])}, "morph-only": {"landscape": "unused"}}
    config = CooptConfig(name, grid=GRID, n_runs=2, generations=GENERATIONS, pop_size=4,
                         **extra.get(name, {}))
    opt = make_optimizer(config)
    return opt, lambda key=0: opt.init(key)


def _trainer(config):
    opt = config.make(GRID)
    return opt, lambda key=0: opt.init(IDS, seed=key)


# every optimizer: (the optimizer, init(key) -> a fresh state; another key, another run)
OPTIMIZERS = {**{f"coopt-{name}": (lambda name=name: _coopt(name)) for name in ALGORITHMS},
              "trainer-afpo": lambda: _trainer(AFPOConfig(pop_size=4, generations=GENERATIONS)),
              "trainer-pgpe": lambda: _trainer(ESConfig(pop_size=4, generations=GENERATIONS))}


@pytest.fixture(params=list(OPTIMIZERS))
def optimizer(request):
    return OPTIMIZERS[request.param]()


def fitness_of(cands: Candidates) -> np.ndarray:
    """A deterministic answer of shape ``cands.shape``, one NaN (a failed evaluation) in it."""
    fitness = np.sin(0.37 * cands.body_id + cands.weights.sum(axis=-1))
    fitness.reshape(-1)[1] = np.nan
    return fitness


def step(opt, state):
    cands, state = opt.ask(state)
    return opt.tell(state, cands, fitness_of(cands))


def test_every_optimizer_is_one():
    for make in OPTIMIZERS.values():
        assert isinstance(make()[0], Optimizer)
    assert issubclass(AskTellError, ValueError)


def test_ask_is_pure_and_its_candidates_and_state_are_frozen(optimizer):
    opt, init = optimizer
    state, _ = step(opt, init())
    before = state.to_arrays()
    cands, asked = opt.ask(state)
    again, _ = opt.ask(state)
    for name in ("body_id", "weights"):
        np.testing.assert_array_equal(getattr(cands, name), getattr(again, name))
        with pytest.raises(ValueError, match="read-only"):
            getattr(cands, name)[...] = 0
    assert state.pending is None and asked.pending is cands
    assert (cands.generation, cands.ask_id) == (state.generation, state.ask_id + 1) == (1, 2)
    assert cands.shape == cands.weights.shape[:-1] and len(cands) == cands.shape[0]
    for name, value in state.to_arrays().items():                 # the state asked is unchanged
        np.testing.assert_array_equal(value, before[name])
    for f in dataclasses.fields(state):
        value = getattr(state, f.name)
        arrays = value.arrays().values() if hasattr(value, "arrays") else [value]
        for a in arrays:
            if isinstance(a, np.ndarray):
                with pytest.raises(ValueError, match="read-only"):
                    a[...] = 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.generation = 5


def test_an_unanswered_ask_refuses_another_ask_and_a_save(optimizer):
    opt, init = optimizer
    cands, asked = opt.ask(init())
    with pytest.raises(AskTellError, match="not been told"):
        opt.ask(asked)
    with pytest.raises(AskTellError, match="awaiting tell"):
        asked.to_arrays()


def test_tell_must_answer_the_latest_ask_once(optimizer):
    opt, init = optimizer
    state = init()
    cands, asked = opt.ask(state)
    with pytest.raises(AskTellError, match="latest ask"):
        opt.tell(state, cands, fitness_of(cands))                 # tell before ask
    told, _ = opt.tell(asked, cands, fitness_of(cands))
    with pytest.raises(AskTellError, match="latest ask"):
        opt.tell(told, cands, fitness_of(cands))                  # answered twice
    fresh, asked2 = opt.ask(told)
    with pytest.raises(AskTellError, match="latest ask"):
        opt.tell(asked2, cands, fitness_of(cands))                # stale: an earlier ask's
    other, _ = opt.ask(step(opt, init(1))[0])                    # another run (seed)
    assert other.ask_id == fresh.ask_id and other.shape == fresh.shape
    with pytest.raises(AskTellError, match="latest ask"):
        opt.tell(asked2, other, fitness_of(other))                # another run's, same ask id
    opt.tell(asked2, fresh, fitness_of(fresh))                    # the right one still works


def test_tell_refuses_results_of_another_shape(optimizer):
    opt, init = optimizer
    cands, asked = opt.ask(init())
    good = fitness_of(cands)
    for bad in (np.append(good, 0.0) if good.ndim == 1 else good[:, :-1], good.reshape(-1, 1),
                good.reshape(-1)[:-1], np.zeros(0)):
        with pytest.raises(AskTellError, match="results of shape"):
            opt.tell(asked, cands, bad)
    opt.tell(asked, cands, good.tolist())                         # nested lists are fine


def test_done_after_the_configured_generations_then_ask_refuses(optimizer):
    opt, init = optimizer
    state, told = init(), []
    while not opt.done(state):
        state, metrics = step(opt, state)
        told.append(metrics["generation"])
    assert told == list(range(GENERATIONS)) and state.generation == GENERATIONS
    with pytest.raises(AskTellError, match="done"):
        opt.ask(state)


def test_a_state_saved_mid_run_and_restored_asks_exactly_the_same(optimizer, tmp_path):
    opt, init = optimizer
    state = init()
    for _ in range(2):
        state, _ = step(opt, state)
    store.save_arrays(tmp_path / "state.npz", state.to_arrays())  # through the file: no pickles
    arrays = store.load_arrays(tmp_path / "state.npz")
    assert list(arrays) == list(state.to_arrays())
    restored = [init().restored(arrays)]                          # as the sweep and the driver do
    for copy in restored:
        a, b = state, copy
        while not opt.done(a):
            (ca, a), (cb, b) = opt.ask(a), opt.ask(b)
            for name in ("body_id", "weights"):
                np.testing.assert_array_equal(getattr(ca, name), getattr(cb, name))
            if ca.individuals is not None:
                for name, value in ca.individuals.arrays().items():
                    np.testing.assert_array_equal(value, getattr(cb.individuals, name))
            (a, ma), (b, mb) = opt.tell(a, ca, fitness_of(ca)), opt.tell(b, cb, fitness_of(cb))
            np.testing.assert_array_equal(ma["best_fitness"], mb["best_fitness"])
        final_a, final_b = a.to_arrays(), b.to_arrays()
        assert list(final_a) == list(final_b)
        for name, value in final_a.items():
            np.testing.assert_array_equal(value, final_b[name])


def test_restoring_needs_every_saved_array(optimizer):
    opt, init = optimizer
    arrays = step(opt, init())[0].to_arrays()
    for name in ("generation", "rng_state", next(iter(reversed(arrays)))):
        with pytest.raises(ValueError, match="lacks"):
            init().restored({k: v for k, v in arrays.items() if k != name})
    with pytest.raises(ValueError, match="shape"):
        init().restored({**arrays, "rng_state": arrays["rng_state"][..., None]})


def test_inherit_revises_the_pending_ask_and_the_tell_must_answer_the_revision(optimizer):
    opt, init = optimizer
    state, _ = step(opt, init())
    cands, asked = opt.ask(state)
    with pytest.raises(AskTellError, match="must answer the latest ask"):
        opt.inherit(state, cands, cands.weights)                   # nothing pending there
    with pytest.raises(AskTellError, match="controllers of shape"):
        opt.inherit(asked, cands, cands.weights[:-1])
    learned = cands.weights + 0.5 * (cands.weights.shape[-1] > 0)
    revised, asked = opt.inherit(asked, cands, learned)
    np.testing.assert_array_equal(revised.weights, learned)
    np.testing.assert_array_equal(revised.body_id, cands.body_id)
    assert revised.ask_id == cands.ask_id and asked.pending is revised
    if revised.individuals is not None:
        np.testing.assert_array_equal(revised.individuals.weights, learned)
    if cands.weights.size:
        with pytest.raises(AskTellError, match="must answer the latest ask"):
            opt.tell(asked, cands, fitness_of(cands))              # the unrevised ask is stale
    told, _ = opt.tell(asked, revised, fitness_of(revised))
    assert told.generation == state.generation + 1
