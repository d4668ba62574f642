"""The landscape's controller trainer: the paper's AFPO, for many fixed bodies at once.

It follows the authors' sweep code (``algorithms.AFPO``, ``population.py``, ``brain.CENTRALIZED``)
rule for rule, so a landscape swept here estimates each body's fitness the way the paper's did:

* Controller: the body's own MLP (2 + 2 * points inputs, 32 ReLU units, one output per
  actuator, ``nn.Linear`` init for those sizes), stored in the padded layout of ``evo.mlp``
  with the weights outside the body's network fixed at 0 (``evo.mlp.body_init_bounds``).
* Generations: ``generations`` counts the initial population, as the paper's
  ``for gen in range(1, 300)`` does: 20 + 299 * 21 = 6,299 episodes per body, and a fitness
  curve of 300 values (the best after each selection, the initial population's first).
* Each generation: one offspring per parent (parent order; N(0, sigma^2) on every weight of
  the body's network), then ``n_newcomers`` fresh random controllers; selection over
  parents + offspring + newcomers by ``evo.selection.sweep_select`` (non-strict dominance,
  ties to the later member, whole domination-count levels, the overflowing level filled at
  random); then every survivor's age grows by one. Offspring inherit their parent's age,
  newcomers enter at 0; the initial population is only sorted, not aged.

Every body's run has its own PCG64 stream from ``(seed, morphology_id)``, used for its
mutations, newcomers and selection draws, so a run never depends on which bodies share its
batch. Call shape (evosax's, with pyribs' ordering contract)::

    trainer = AFPO("3x3", AFPOConfig())
    state = trainer.init(morphology_ids, seed=0)
    while not trainer.done(state):
        cands, state = trainer.ask(state)            # weights (M, K, W)
        fitness = ...                                # (M, K); [m, k] answers cands.weights[m, k]
        state, metrics = trainer.tell(state, cands, fitness)
"""

from __future__ import annotations

import dataclasses
import os
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import numpy as np

from evo import mlp
from evo.evaluators import Evaluator, answers
from evo.optimizer import Candidates, Optimizer, OptimizerState
from evo.population import read_only
from evo.rng import keyed_rng, pack_rng, unpack_rng
from evo.selection import sweep_domination_counts, sweep_order, sweep_select
from voxtaichi.mlp import HIDDEN_DIM, mlp_dims
from voxtaichi.morphology import bodies_from_ids

TRAINER_NAME = "afpo-paper"
TRAINER_VERSION = 2  # 1 was a deterministic Pareto-count AFPO with 300 rounds after the initial population



@dataclasses.dataclass(frozen=True)
class AFPOConfig:
    """AFPO settings (the paper's defaults).

    Attributes:
        pop_size: population size per morphology.
        generations: generations including the initial population (the paper's 300 = the
            initial population and 299 rounds of offspring).
        sigma: standard deviation of the Gaussian noise added to every weight.
        n_newcomers: random controllers injected per generation.
        hidden_dim: controller hidden width.
    """

    pop_size: int = 20
    generations: int = 300
    sigma: float = 0.1
    n_newcomers: int = 1
    hidden_dim: int = HIDDEN_DIM

    def __post_init__(self):
        if self.pop_size < 1 or self.generations < 1 or self.n_newcomers < 0:
            raise ValueError(f"invalid AFPOConfig {self}: need pop_size >= 1, generations >= 1, "
                             "n_newcomers >= 0")
        if not self.sigma >= 0:
            raise ValueError(f"invalid AFPOConfig {self}: sigma must be >= 0")

    @property
    def episodes_per_morphology(self) -> int:
        """Episodes one morphology costs: pop_size + (generations - 1) * (pop_size + n_newcomers)."""
        return self.pop_size + (self.generations - 1) * (self.pop_size + self.n_newcomers)

    def make(self, grid, task: str | None = None) -> "AFPO":
        """The trainer these settings configure, for controllers of `task` (default Walker-v0)."""
        return AFPO(grid, self, task=task)

    def manifest_entry(self) -> dict:
        """How a landscape manifest names this trainer (its settings are the sweep's own fields)."""
        return {"name": TRAINER_NAME, "version": TRAINER_VERSION}


@dataclasses.dataclass(frozen=True, kw_only=True)
class TrainerState(OptimizerState):
    """What every controller trainer's state holds (arrays read-only).

    Attributes:
        morphology_ids: int64 (M,).
        seed: the run seed.
        generation: next generation to ask (0 before the initial population is told).
        rng_state: uint64 (M, 6), each morphology's PCG64 state.
        ask_id: number of asks so far; the id of the latest ask.
        pending: the latest ask's candidates while not yet told, else None.
    """

    morphology_ids: np.ndarray
    seed: int
    generation: int
    rng_state: np.ndarray
    ask_id: int = 0
    pending: Candidates | None = None

    @property
    def n_morphologies(self) -> int:
        return len(self.morphology_ids)

    def restored(self, arrays) -> "TrainerState":
        """This fresh state (``init`` of the same ids and seed) advanced to the saved ``arrays``.

        Raises:
            ValueError: if ``arrays`` belong to other morphologies or another seed, or lack
                a field or have a field of another rank or leading length.
        """
        if (not np.array_equal(arrays.get("morphology_ids"), self.morphology_ids)
                or int(arrays.get("seed", -1)) != self.seed):
            raise ValueError("the saved trainer state is of other morphologies or another seed")
        return super().restored(arrays)


@dataclasses.dataclass(frozen=True, kw_only=True)
class AFPOState(TrainerState):
    """M AFPO runs: the populations, best first.

    Attributes:
        weights: float64 (M, P, W) population, best first (P = 0 before generation 0).
        fitness: float64 (M, P), fitness[m, p] of weights[m, p].
        age: int64 (M, P).
        init_bound: float64 (M, W), each body's init bounds (0 outside its own network).
        start: float64 (M, W), controllers the initial population mutates (lifetime learning,
            ``evo.coopt.learning``), or None for uniformly random initial populations (the
            sweep; None is not saved, so its checkpoints are as they always were).
    """

    weights: np.ndarray
    fitness: np.ndarray
    age: np.ndarray
    init_bound: np.ndarray
    start: np.ndarray | None = None


def morphology_rng(seed: int, morphology_id: int) -> np.random.Generator:
    """The random stream of one morphology's run: PCG64(SeedSequence([seed, id]))."""
    return keyed_rng(seed, morphology_id)


class AFPO(Optimizer):
    """Controller optimiser for fixed bodies; holds static configuration only.

    Its candidates (``Candidates.for_bodies``) are float64 (M, K, W) controllers, K = pop_size
    in generation 0 and pop_size + n_newcomers later: per morphology first the offspring in
    parent order, then the newcomers; the tell's fitness is float (M, K). Its metrics:
    ``best_fitness`` float64 (M,) and ``mean_fitness`` float64 (M,) of the population.

    Args:
        grid: "RxC" text or (R, C); fixes the padded controller layout.
        config: AFPO settings.
        n_threads: threads drawing the morphologies' random numbers in ``ask`` (default:
            all CPUs, at most 16); each morphology has its own stream, so results do not
            depend on it.
    """

    name = TRAINER_NAME
    version = TRAINER_VERSION

    def __init__(self, grid, config: AFPOConfig = AFPOConfig(), n_threads: int | None = None,
                 task: str | None = None):
        self.grid = mlp.grid_shape(grid)
        self.task = task
        self.config = config
        self.n_threads = max(1, n_threads or min(os.cpu_count() or 1, 16))
        self.dims = mlp_dims(self.grid, config.hidden_dim, task)

    def init(self, morphology_ids, seed: int, bodies=None, centers=None, keys=None) -> AFPOState:
        """Starts one run per morphology.

        Args:
            morphology_ids: int (M,) ids; each seeds its own stream with ``seed``.
            seed: run seed.
            bodies: int (M, R, C), the bodies (default: decoded from the ids), which size
                each controller's own network.
            centers: float64 (M, W), controllers to start from (lifetime learning): the
                initial population is pop_size Gaussian mutants of each (sigma on the body's
                own weights) instead of uniformly random controllers.
            keys: int (M, k), each run's stream ``keyed_rng(seed, *keys[m])`` instead of
                ``morphology_rng(seed, morphology_ids[m])``.

        Returns:
            A state whose first ask gives the initial population.
        """
        ids = np.asarray(morphology_ids, np.int64).reshape(-1)
        streams = ([morphology_rng(seed, i) for i in ids] if keys is None else
                   [keyed_rng(seed, *k) for k in np.asarray(keys)])
        rng_state = np.array([pack_rng(r) for r in streams], np.uint64).reshape(len(ids), 6)
        bodies = bodies_from_ids(ids, self.grid) if bodies is None else np.asarray(bodies)
        bound = np.array([mlp.body_init_bounds(b, self.config.hidden_dim, self.task) for b in bodies])
        n_params = self.dims.n_params
        return AFPOState(morphology_ids=read_only(ids.copy()), seed=int(seed), generation=0,
                         weights=read_only(np.zeros((len(ids), 0, n_params))),
                         fitness=read_only(np.zeros((len(ids), 0))),
                         age=read_only(np.zeros((len(ids), 0), np.int64)),
                         init_bound=read_only(bound.reshape(len(ids), n_params)),
                         rng_state=read_only(rng_state),
                         start=None if centers is None else read_only(
                             np.array(centers, np.float64).reshape(len(ids), n_params)))

    def _map_rows(self, fn, m_count: int) -> None:
        n_threads = min(self.n_threads, m_count)
        if n_threads > 1:
            with ThreadPoolExecutor(n_threads) as pool:
                list(pool.map(fn, range(m_count)))
        else:
            for m in range(m_count):
                fn(m)

    def _ask(self, state: AFPOState) -> tuple[Candidates, AFPOState]:
        """Offspring (N(0, sigma^2) on the body's own weights) and newcomers, row by row."""
        cfg, m_count, n_params = self.config, state.n_morphologies, self.dims.n_params
        n_parents = state.weights.shape[1]
        n_new = cfg.pop_size if state.generation == 0 else cfg.n_newcomers
        n_off = 0 if state.generation == 0 else n_parents
        weights = np.empty((m_count, n_off + n_new, n_params))
        rng_state = np.empty_like(state.rng_state)

        def draw(m: int) -> None:  # touches only row m: safe to run rows in parallel
            rng = unpack_rng(state.rng_state[m])
            bound = state.init_bound[m]
            if n_off:
                offspring = weights[m, :n_off]
                rng.standard_normal(out=offspring)
                offspring *= np.where(bound > 0, cfg.sigma, 0.0)  # the body's own weights only
                offspring += state.weights[m]
            if n_off == 0 and state.start is not None:  # an initial population around a controller
                mutants = weights[m]
                rng.standard_normal(out=mutants)
                mutants *= np.where(bound > 0, cfg.sigma, 0.0)
                mutants += state.start[m]
            else:
                weights[m, n_off:] = rng.uniform(-bound, bound, size=(n_new, n_params))
            rng_state[m] = pack_rng(rng)

        self._map_rows(draw, m_count)
        return (Candidates.for_bodies(state.morphology_ids, weights),
                dataclasses.replace(state, rng_state=read_only(rng_state)))

    def _tell(self, state: AFPOState, fitness: np.ndarray
              ) -> tuple[AFPOState, dict[str, np.ndarray]]:
        """Selects survivors from parents and the evaluated candidates (fitness (M, K)).

        Generation 0 only sorts the initial population (``evo.selection.sweep_order``);
        later generations select with ``evo.selection.sweep_select`` (drawing from each
        morphology's stream) and then age every survivor by one.
        """
        expected = fitness.shape
        m_count, n_parents = state.n_morphologies, state.weights.shape[1]
        initial = state.generation == 0
        pool_fitness = np.concatenate([state.fitness, fitness], axis=1)
        new_age = np.zeros(expected, np.int64)
        new_age[:, :0 if initial else n_parents] = state.age
        pool_age = np.concatenate([state.age, new_age], axis=1)
        keep = np.empty((m_count, pool_fitness.shape[1] if initial else self.config.pop_size), np.int64)
        rng_state = state.rng_state.copy()

        for m in range(m_count):  # Python-level work: threads would only contend for the GIL
            f, a = pool_fitness[m], pool_age[m]
            if initial:
                keep[m] = sweep_order(f, a, sweep_domination_counts(f, a))
                continue
            rng = unpack_rng(state.rng_state[m])
            keep[m] = sweep_select(f, a, self.config.pop_size, rng)
            rng_state[m] = pack_rng(rng)
        rows = np.broadcast_to(np.arange(m_count)[:, None], keep.shape)
        weights = np.empty(keep.shape + (self.dims.n_params,))
        old = keep < n_parents
        weights[old] = state.weights[rows[old], keep[old]]
        weights[~old] = state.pending.weights[rows[~old], keep[~old] - n_parents]
        fitness_kept = np.take_along_axis(pool_fitness, keep, axis=1)
        age = np.take_along_axis(pool_age, keep, axis=1) + (0 if initial else 1)
        new_state = dataclasses.replace(state, weights=read_only(weights),
                                        fitness=read_only(fitness_kept),
                                        age=read_only(age), rng_state=read_only(rng_state))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows give NaN
            mean = np.nanmean(fitness_kept, axis=1)
        metrics = {"best_fitness": fitness_kept[:, 0].copy(), "mean_fitness": mean}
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
            generation's selection, the initial population's first.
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
                      config=AFPOConfig(), precision: str = "f64",
                      arch: str = "cpu", callback: Callable[[dict], None] | None = None,
                      checkpoint: Callable[[dict], None] | None = None,
                      checkpoint_seconds: float = 300.0, resume=None,
                      task: str | None = None) -> TrainResult:
    """Trains a controller for every body, evaluating each generation's candidates in one batch.

    Args:
        bodies: int (M, R, C), all on one grid; bodies[m] has id morphology_ids[m].
        morphology_ids: int (M,).
        evaluate: ``evaluate(bodies (N, R, C), weights (N, W), precision=, arch=) -> dict``
            with ``fitness`` float64 (N,) (row i answers row i) and optionally ``env_steps``.
        seed: run seed.
        config: the trainer's settings (``AFPOConfig`` or ``evo.trainers.es.ESConfig``); its
            ``make(grid)`` builds the trainer.
        precision, arch: passed to ``evaluate``.
        callback: called after each tell with the metrics dict.
        checkpoint: called after a tell, once ``checkpoint_seconds`` have passed since the
            start or the last call (and the run is not done), with the run so far as named
            arrays (``evo.store.save_arrays``-ready).
        checkpoint_seconds: seconds of work between checkpoint calls (<= 0: every generation).
        resume: arrays a ``checkpoint`` call received; the run continues from there and ends
            exactly as if it had never stopped.
        task: the task's name (default Walker-v0): it sizes the controllers; ``evaluate``
            must run the same task.

    Returns:
        The TrainResult.

    Raises:
        ValueError: if the evaluator returns the wrong number of fitness values, or
            ``resume`` is not a checkpoint of these bodies, seed and settings.
    """
    bodies = np.asarray(bodies)
    m_count = np.asarray(morphology_ids).size
    if bodies.ndim != 3 or bodies.shape[0] != m_count:
        raise ValueError(f"bodies of shape {bodies.shape} for {m_count} morphology ids")
    trainer = config.make(bodies.shape[1:], task)
    state = trainer.init(morphology_ids, seed, bodies)
    history = np.full((m_count, config.generations), np.nan)
    n_episodes = env_steps = 0
    if resume is not None:
        state = state.restored({k[6:]: v for k, v in resume.items() if k.startswith("state.")})
        if np.shape(resume.get("history")) != history.shape:
            raise ValueError("the saved fitness history has another shape: other settings")
        history = np.array(resume["history"], np.float64)
        n_episodes, env_steps = int(resume["n_episodes"]), int(resume["env_steps"])
    repeated: dict[int, np.ndarray] = {}
    last_checkpoint = time.monotonic()
    while not trainer.done(state):
        cands, state = trainer.ask(state)
        n_cands = cands.weights.shape[1]
        if n_cands not in repeated:
            repeated[n_cands] = np.repeat(bodies, n_cands, axis=0)
        out = evaluate(repeated[n_cands], cands.weights.reshape(m_count * n_cands, -1),
                       precision=precision, arch=arch)
        fitness, steps = answers(out, m_count * n_cands)
        n_episodes += fitness.size
        env_steps += int(steps.sum())
        state, metrics = trainer.tell(state, cands, fitness.reshape(m_count, n_cands))
        history[:, metrics["generation"]] = metrics["best_fitness"]
        if callback is not None:
            callback(metrics)
        if (checkpoint is not None and not trainer.done(state)
                and time.monotonic() - last_checkpoint >= checkpoint_seconds):
            checkpoint({**{f"state.{k}": v for k, v in state.to_arrays().items()},
                        "history": history, "n_episodes": np.int64(n_episodes),
                        "env_steps": np.int64(env_steps)})
            last_checkpoint = time.monotonic()
    best_fitness, best_weights = trainer.best(state)
    return TrainResult(morphology_ids=state.morphology_ids.copy(), best_fitness=best_fitness,
                       fitness_per_generation=history, best_weights=best_weights,
                       n_episodes=n_episodes, env_steps=env_steps)
