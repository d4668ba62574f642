"""Age-fitness Pareto optimisation (AFPO) of controllers for many fixed bodies at once.

One ``AFPOState`` holds M independent AFPO runs (one per morphology), each with its own
random stream derived only from ``(seed, morphology_id)``, so a run's result never depends
on which other morphologies share its batch. Call shape (evosax's, with pyribs' ordering
contract)::

    trainer = AFPO("3x3", AFPOConfig())
    state = trainer.init(morphology_ids, seed=0)
    while not trainer.done(state):
        cands, state = trainer.ask(state)            # weights (M, K, W)
        fitness = ...                                # (M, K); [m, k] answers cands.weights[m, k]
        state, metrics = trainer.tell(state, cands, fitness)

Generation 0 asks for ``pop_size`` random controllers per morphology. Every later
generation asks for ``pop_size + n_newcomers`` candidates per morphology: first one
offspring per parent (parent order; parent + N(0, sigma^2) on every weight), then the
newcomers (fresh random controllers). A full run costs
``pop_size + generations * (pop_size + n_newcomers)`` episodes per morphology
(20 + 300 * 21 = 6320 with the paper's settings).

Selection (exact rules):
  * The pool is parents + offspring + newcomers. Candidate j dominates i when
    f_j >= f_i and a_j <= a_i with at least one strict (maximise fitness f, minimise age a).
  * A candidate's rank is the number of pool members dominating it (as in the paper's
    code); NaN fitness ranks after every finite candidate, so a NaN is never preferred to a
    finite candidate and is never reported as best.
  * The pool is sorted by (rank ascending, fitness descending, age ascending, pool
    position) and the first ``pop_size`` survive, stored in that order. The fittest
    candidate always has rank 0, so population index 0 is the best controller so far and
    the best fitness never decreases.

Ages (exact rules): the initial controllers and newcomers enter with age 0, offspring
inherit their parent's age, and after each selection every survivor's age grows by one.
So in generation g >= 1 the newcomer (age 0) is strictly the youngest and always has rank 0.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import numpy as np

from evo import mlp
from evo.evaluators import Evaluator

_U64 = (1 << 64) - 1


@dataclasses.dataclass(frozen=True)
class AFPOConfig:
    """AFPO settings (the paper's defaults).

    Attributes:
        pop_size: population size per morphology.
        generations: generations after the initial population.
        sigma: standard deviation of the Gaussian noise added to every weight.
        n_newcomers: random controllers injected per generation.
        hidden_dim: controller hidden width.
    """

    pop_size: int = 20
    generations: int = 300
    sigma: float = 0.1
    n_newcomers: int = 1
    hidden_dim: int = mlp.HIDDEN_DIM

    def __post_init__(self):
        if self.pop_size < 1 or self.generations < 0 or self.n_newcomers < 0:
            raise ValueError(f"invalid AFPOConfig {self}: need pop_size >= 1, generations >= 0, "
                             "n_newcomers >= 0")
        if not self.sigma >= 0:
            raise ValueError(f"invalid AFPOConfig {self}: sigma must be >= 0")

    @property
    def episodes_per_morphology(self) -> int:
        """Episodes one morphology costs: pop_size + generations * (pop_size + n_newcomers)."""
        return self.pop_size + self.generations * (self.pop_size + self.n_newcomers)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True)
class AFPOState:
    """Everything that changes during M AFPO runs; arrays are read-only.

    Attributes:
        morphology_ids: int64 (M,).
        seed: the run seed.
        generation: next generation to ask (0 before the initial population is told).
        weights: float64 (M, P, W) population, best first (P = 0 before generation 0).
        fitness: float64 (M, P), fitness[m, p] of weights[m, p].
        age: int64 (M, P).
        rng_state: uint64 (M, 6), each morphology's PCG64 state.
        ask_id: number of asks so far; the id of the latest ask.
        pending: float64 (M, K, W), the latest asked candidates not yet told, or None.
    """

    morphology_ids: np.ndarray
    seed: int
    generation: int
    weights: np.ndarray
    fitness: np.ndarray
    age: np.ndarray
    rng_state: np.ndarray
    ask_id: int = 0
    pending: np.ndarray | None = None

    @property
    def n_morphologies(self) -> int:
        return len(self.morphology_ids)


@dataclasses.dataclass(frozen=True)
class Candidates:
    """Controllers asked for evaluation.

    Attributes:
        weights: float64 (M, K, W), read-only; row [m, k] is to be run on morphology m.
        morphology_ids: int64 (M,).
        generation: the generation asked (0 = initial population).
        ask_id: matches ``AFPOState.ask_id`` of the state returned with it.
    """

    weights: np.ndarray
    morphology_ids: np.ndarray
    generation: int
    ask_id: int


def _pack_rng(bit_generator: np.random.PCG64) -> list[int]:
    s = bit_generator.state
    st, inc = s["state"]["state"], s["state"]["inc"]
    return [st >> 64, st & _U64, inc >> 64, inc & _U64, s["has_uint32"], s["uinteger"]]


def _unpack_rng(row: np.ndarray) -> np.random.Generator:
    hi, lo, inc_hi, inc_lo, has_uint32, uinteger = (int(v) for v in row)
    bit_generator = np.random.PCG64(0)
    bit_generator.state = {"bit_generator": "PCG64",
                           "state": {"state": hi << 64 | lo, "inc": inc_hi << 64 | inc_lo},
                           "has_uint32": has_uint32, "uinteger": uinteger}
    return np.random.Generator(bit_generator)


def morphology_rng(seed: int, morphology_id: int) -> np.random.Generator:
    """The random stream of one morphology's run: PCG64(SeedSequence([seed, id]))."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), int(morphology_id)])))


def pareto_order(fitness: np.ndarray, age: np.ndarray) -> np.ndarray:
    """Sorts each pool row by (domination count, -fitness, age, position), NaN last.

    Args:
        fitness: float64 (M, K), maximised; NaN marks failed evaluations.
        age: int64 (M, K), minimised.

    Returns:
        int64 (M, K): per row, pool positions in selection order.
    """
    finite = ~np.isnan(fitness)
    f = np.where(finite, fitness, -np.inf)
    fi, fj = f[:, :, None], f[:, None, :]
    ai, aj = age[:, :, None], age[:, None, :]
    dominated = (fj >= fi) & (aj <= ai) & ((fj > fi) | (aj < ai)) & finite[:, None, :]
    rank = np.where(finite, dominated.sum(-1), fitness.shape[1])
    position = np.broadcast_to(np.arange(fitness.shape[1]), fitness.shape)
    return np.lexsort((position, age, -f, rank), axis=-1)


class AFPO:
    """Controller optimiser for fixed bodies; holds static configuration only.

    Args:
        grid: "RxC" text or (R, C); fixes the controller's layout.
        config: AFPO settings.
        n_threads: threads drawing the morphologies' random numbers in ``ask`` (default:
            all CPUs, at most 16); each morphology has its own stream, so results do not
            depend on it.
    """

    def __init__(self, grid, config: AFPOConfig = AFPOConfig(), n_threads: int | None = None):
        self.grid = mlp.grid_shape(grid)
        self.config = config
        self.n_threads = max(1, n_threads or min(os.cpu_count() or 1, 16))
        self.dims = mlp.mlp_dims(self.grid, config.hidden_dim)

    def init(self, morphology_ids, seed: int) -> AFPOState:
        """Starts one run per morphology.

        Args:
            morphology_ids: int (M,) ids; each seeds its own stream with ``seed``.
            seed: run seed.

        Returns:
            A state whose first ask gives the initial population.
        """
        ids = np.asarray(morphology_ids, np.int64).reshape(-1)
        rng_state = np.array([_pack_rng(morphology_rng(seed, i).bit_generator) for i in ids],
                             np.uint64).reshape(len(ids), 6)
        n_params = self.dims.n_params
        return AFPOState(morphology_ids=_frozen(ids.copy()), seed=int(seed), generation=0,
                         weights=_frozen(np.zeros((len(ids), 0, n_params))),
                         fitness=_frozen(np.zeros((len(ids), 0))),
                         age=_frozen(np.zeros((len(ids), 0), np.int64)),
                         rng_state=_frozen(rng_state))

    def done(self, state: AFPOState) -> bool:
        """Whether all ``generations`` generations after the initial one have been told."""
        return state.generation > self.config.generations

    def ask(self, state: AFPOState) -> tuple[Candidates, AFPOState]:
        """Proposes the next candidates; a pure function of ``state``.

        Returns:
            (candidates, state): candidates.weights is float64 (M, K, W) with K = pop_size
            in generation 0 and pop_size + n_newcomers later, per morphology first the
            offspring in parent order, then the newcomers. The returned state expects a
            ``tell`` with exactly these candidates.
        """
        cfg, m_count, n_params = self.config, state.n_morphologies, self.dims.n_params
        n_parents = state.weights.shape[1]
        n_new = cfg.pop_size if state.generation == 0 else cfg.n_newcomers
        n_off = 0 if state.generation == 0 else n_parents
        weights = np.empty((m_count, n_off + n_new, n_params))
        rng_state = np.empty_like(state.rng_state)

        def draw(m: int) -> None:  # touches only row m: safe to run rows in parallel
            rng = _unpack_rng(state.rng_state[m])
            if n_off:
                offspring = weights[m, :n_off]
                rng.standard_normal(out=offspring)
                offspring *= cfg.sigma
                offspring += state.weights[m]
            weights[m, n_off:] = mlp.init_weights(rng, n_new, self.grid, cfg.hidden_dim)
            rng_state[m] = _pack_rng(rng.bit_generator)

        n_threads = min(self.n_threads, m_count)
        if n_threads > 1:
            with ThreadPoolExecutor(n_threads) as pool:
                list(pool.map(draw, range(m_count)))
        else:
            for m in range(m_count):
                draw(m)
        ask_id = state.ask_id + 1
        cands = Candidates(weights=_frozen(weights), morphology_ids=state.morphology_ids,
                           generation=state.generation, ask_id=ask_id)
        return cands, dataclasses.replace(state, rng_state=_frozen(rng_state), ask_id=ask_id,
                                          pending=weights)

    def tell(self, state: AFPOState, candidates: Candidates,
             fitness: np.ndarray) -> tuple[AFPOState, dict[str, np.ndarray]]:
        """Selects survivors from parents and the evaluated candidates.

        Args:
            state: the state returned by the ask that produced ``candidates``.
            candidates: that ask's candidates.
            fitness: float (M, K); fitness[m, k] answers candidates.weights[m, k]; NaN = failed.

        Returns:
            (state, metrics): metrics has ``generation`` (int, the generation just told),
            ``best_fitness`` float64 (M,) and ``mean_fitness`` float64 (M,) of the population.

        Raises:
            ValueError: if ``candidates`` is not the latest ask of ``state`` or fitness has
                the wrong shape.
        """
        if (state.pending is None or not isinstance(candidates, Candidates)
                or candidates.ask_id != state.ask_id
                or not (candidates.weights is state.pending
                        or np.array_equal(candidates.weights, state.pending))):
            raise ValueError("tell() must answer the latest ask() of this state: got "
                             f"candidates of ask {getattr(candidates, 'ask_id', None)}, state expects "
                             f"{state.ask_id if state.pending is not None else 'an ask() first'}")
        fitness = np.asarray(fitness, np.float64)
        expected = state.pending.shape[:2]
        if fitness.shape != expected:
            raise ValueError(f"fitness must have shape (M, K) = {expected}, got {fitness.shape}")
        n_parents = state.weights.shape[1]
        n_off = 0 if state.generation == 0 else n_parents
        pool_fitness = np.concatenate([state.fitness, fitness], axis=1)
        new_age = np.zeros((state.n_morphologies, expected[1]), np.int64)
        new_age[:, :n_off] = state.age
        pool_age = np.concatenate([state.age, new_age], axis=1)
        keep = pareto_order(pool_fitness, pool_age)[:, :self.config.pop_size]
        rows = np.broadcast_to(np.arange(state.n_morphologies)[:, None], keep.shape)
        weights = np.empty(keep.shape + (self.dims.n_params,))
        old = keep < n_parents
        weights[old] = state.weights[rows[old], keep[old]]
        weights[~old] = state.pending[rows[~old], keep[~old] - n_parents]
        fitness_kept = np.take_along_axis(pool_fitness, keep, axis=1)
        age = np.take_along_axis(pool_age, keep, axis=1) + 1
        new_state = dataclasses.replace(state, generation=state.generation + 1, pending=None,
                                        weights=_frozen(weights), fitness=_frozen(fitness_kept),
                                        age=_frozen(age))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows give NaN
            mean = np.nanmean(fitness_kept, axis=1)
        metrics = {"generation": state.generation, "best_fitness": fitness_kept[:, 0].copy(),
                   "mean_fitness": mean}
        return new_state, metrics

    @staticmethod
    def best(state: AFPOState) -> tuple[np.ndarray, np.ndarray]:
        """Best controller so far per morphology.

        Returns:
            (fitness float64 (M,), weights float64 (M, W)): exactly the evaluated values.
        """
        return state.fitness[:, 0].copy(), state.weights[:, 0].copy()


@dataclasses.dataclass(frozen=True)
class TrainResult:
    """Outcome of training controllers for M bodies.

    Attributes:
        morphology_ids: int64 (M,).
        best_fitness: float64 (M,), fitness of best_weights as evaluated.
        fitness_per_generation: float64 (M, generations), best fitness after each
            generation 1..generations (the initial population is not a column).
        best_weights: float64 (M, W), exactly the weights that were evaluated.
        n_episodes: episodes run.
        env_steps: env steps run (sum of the evaluator's env_steps; 0 if it reports none).
    """

    morphology_ids: np.ndarray
    best_fitness: np.ndarray
    fitness_per_generation: np.ndarray
    best_weights: np.ndarray
    n_episodes: int
    env_steps: int


def train_controllers(bodies: np.ndarray, morphology_ids, evaluate: Evaluator, *, seed: int,
                      config: AFPOConfig = AFPOConfig(), precision: str = "f64",
                      arch: str = "cpu", callback: Callable[[dict], None] | None = None
                      ) -> TrainResult:
    """Runs AFPO for every body, evaluating each generation's candidates in one batch.

    Args:
        bodies: int (M, R, C), all on one grid; bodies[m] has id morphology_ids[m].
        morphology_ids: int (M,).
        evaluate: ``evaluate(bodies (N, R, C), weights (N, W), precision=, arch=) -> dict``
            with ``fitness`` float64 (N,) (row i answers row i) and optionally ``env_steps``.
        seed: run seed.
        config: AFPO settings.
        precision, arch: passed to ``evaluate``.
        callback: called after each tell with the metrics dict.

    Returns:
        The TrainResult.

    Raises:
        ValueError: if the evaluator returns the wrong number of fitness values.
    """
    bodies = np.asarray(bodies)
    trainer = AFPO(bodies.shape[1:], config)
    state = trainer.init(morphology_ids, seed)
    m_count = state.n_morphologies
    if bodies.shape[0] != m_count:
        raise ValueError(f"{bodies.shape[0]} bodies for {m_count} morphology ids")
    history = np.full((m_count, config.generations), np.nan)
    repeated: dict[int, np.ndarray] = {}
    n_episodes = env_steps = 0
    while not trainer.done(state):
        cands, state = trainer.ask(state)
        n_cands = cands.weights.shape[1]
        if n_cands not in repeated:
            repeated[n_cands] = np.repeat(bodies, n_cands, axis=0)
        out = evaluate(repeated[n_cands], cands.weights.reshape(m_count * n_cands, -1),
                       precision=precision, arch=arch)
        fitness = np.asarray(out["fitness"], np.float64)
        if fitness.shape != (m_count * n_cands,):
            raise ValueError(f"evaluator returned fitness of shape {fitness.shape} for "
                             f"{m_count * n_cands} candidates")
        n_episodes += fitness.size
        if "env_steps" in out:
            env_steps += int(np.sum(out["env_steps"]))
        state, metrics = trainer.tell(state, cands, fitness.reshape(m_count, n_cands))
        if metrics["generation"] >= 1:
            history[:, metrics["generation"] - 1] = metrics["best_fitness"]
        if callback is not None:
            callback(metrics)
    best_fitness, best_weights = trainer.best(state)
    return TrainResult(morphology_ids=state.morphology_ids.copy(), best_fitness=best_fitness,
                       fitness_per_generation=history, best_weights=best_weights,
                       n_episodes=n_episodes, env_steps=env_steps)
