"""Brain-body co-optimizers (AFPO, MIP, MAP-Elites) and the two treatments, one run per state.

The rules are those of the authors' co-optimization code (``real_evolution.py``: ``run_afpo``,
``run_qd``) with the paper's settings as defaults:

* An individual is a viable body of the grid and a controller of the grid's padded MLP
  layout (``evo.mlp``; 34-32-9, 1,417 weights, for 3x3), so one controller drives any body.
* Each generation every parent makes one offspring: with probability ``p_body`` (0.5) a
  **body mutation** (a uniformly chosen viable one-cell neighbour; the controller is
  inherited unchanged), otherwise a **brain mutation** (N(0, sigma^2) noise, sigma 0.1, on
  every weight). No crossover. A **random individual** is a uniformly drawn viable body
  with a fresh controller (nn.Linear initialisation).
* **AFPO** (``AgeFitnessPareto``): each generation every parent's age first grows by one,
  then each parent makes one offspring that inherits that age; ``random_injection`` random
  individuals (age 0) follow. The pool (parents, offspring in parent order, random ones) is
  cut to ``pop_size`` by ``evo.selection.coopt_select``. The initial population is
  ``pop_size`` random individuals of age 0.
* **MIP** (``MIP``): AFPO in which a body-mutation offspring starts at age 0.
* **MAP-Elites** (``MapElites``): an archive over (actuator voxels, passive voxels),
  ``evo.selection.map_elites_cell``, 28 cells for 3x3, kept in cell order. It starts by
  inserting ``pop_size`` random individuals; each generation every elite (cell order) makes
  one offspring, ``random_injection`` random individuals follow, and all are inserted in that
  order by ``evo.selection.map_elites_select`` (empty cell, or strictly fitter than the
  current occupant). Ages grow and are inherited as in AFPO but never used.
* **morph-only**: AFPO over bodies alone (every offspring a body mutant, no controller), the
  fitness read from a landscape. **control-only**: AFPO with the body fixed (every offspring
  a brain mutant; a random individual is a fresh controller on that body).

``ALGORITHMS`` maps each name to its ``AlgorithmSpec`` (optimizer class, the paper's
defaults, where fitness comes from, fixed options); code that needs to know what an algorithm
does asks its spec (``algorithm_spec(name)``, ``CooptConfig.spec``), never its name.

Random numbers: run ``r`` draws from ``PCG64(SeedSequence([seed, r]))`` only, so its records
depend on (algorithm, configuration, seed, r) alone. Within a generation the draws are: one
U[0, 1) coin per parent (body iff coin < p_body), then one neighbour index per body mutant
(parent order), then the noise of the brain mutants (parent order, row-major), then each random
individual's body index, then their controllers. Run r of AFPO, MIP and MAP-Elites with
the same seed starts from the same initial individuals.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from evo import mlp
from evo.coopt.learning import Learning
from evo.optimizer import Candidates, Optimizer, OptimizerState
from evo.population import (BODY, BRAIN, INITIAL, NO_CELL, NO_PARENT, RANDOM, Population,
                            read_only)
from evo.rng import keyed_rng, pack_rng, unpack_rng
from evo.selection import (coopt_select, map_elites_cell, map_elites_select,
                           n_map_elites_cells, selected_mask)
from voxtaichi.mlp import mlp_dims
from voxtaichi.bodies import check_grid_fits
from voxtaichi.tasks.suite import DEFAULT_TASK, get_task
from voxtaichi.morphology import (bodies_from_ids, count_materials, design_grid, enumerable,
                                  enumerate_viable, is_viable, morphology_ids, neighbours,
                                  sample_bodies, viability_actuators, viability_rule)
from voxtaichi.runtime import ARCH_NAMES, PRECISION_NAMES  # plain names: Taichi is not started

SIMULATED, LANDSCAPE = "simulated", "landscape"  # AlgorithmSpec.fitness
P_BODY = 0.5  # the paper's body-mutation probability where an algorithm leaves it free
LAYOUT_FIELDS = ("checkpoint_every",)  # never change any record


class CooptConfigError(ValueError):
    """A co-optimization option is invalid, or an output directory holds another configuration."""


def _fail(message: str):
    raise CooptConfigError(message)


@dataclasses.dataclass(frozen=True)
class CooptConfig:
    """Configuration of one co-optimization invocation (every run of it).

    Attributes:
        algorithm: a name in ``ALGORITHMS``.
        grid: body grid, "RxC" (stored canonically, e.g. "3x3").
        pop_size: AFPO population, or the MAP-Elites initial individuals (None: the
            algorithm's default, its ``AlgorithmSpec``).
        generations: generations evaluated, the initial population's included, as the
            sweep counts them (None: default).
        n_runs: runs 0..n_runs-1 (None: default); exclusive with ``run_ids``.
        run_ids: explicit run indices (sorted, unique).
        seed: run r draws from SeedSequence([seed, r]).
        p_body: probability of a body mutation (None: ``P_BODY``; morph-only fixes 1,
            control-only 0).
        sigma: brain mutation noise standard deviation.
        random_injection: random individuals added each generation.
        morphology: the fixed body of control-only.
        landscape: landscape directory of morph-only.
        updated: morph-only reads the landscape's ``updated_fitness`` instead of ``best_fitness``.
        precision, arch: simulator settings, passed to the evaluator.
        task: the task the robots are evaluated on (``voxtaichi.tasks.suite``, by name).
        checkpoint_every: generations between pool chunks and checkpoints (no effect on records).
        learning: lifetime learning of new individuals (``evo.coopt.learning``; None: none).
        budget_episodes: a run stops before the generation that would take its episodes
            (learning's included) past this; ``generations`` then only caps it (None: no cap).
    """

    algorithm: str
    grid: str = "3x3"
    pop_size: int | None = None
    generations: int | None = None
    n_runs: int | None = None
    run_ids: tuple[int, ...] | None = None
    seed: int = 0
    p_body: float | None = None
    sigma: float = 0.1
    random_injection: int = 1
    morphology: int | None = None
    landscape: str | None = None
    updated: bool = False
    precision: str = "f64"
    arch: str = "cpu"
    task: str = DEFAULT_TASK
    checkpoint_every: int = 100
    learning: Learning | None = None
    budget_episodes: int | None = None

    def __post_init__(self):
        put = functools.partial(object.__setattr__, self)
        spec = algorithm_spec(self.algorithm)
        try:
            put("grid", mlp.grid_name(design_grid(self.grid)))
        except ValueError as e:
            _fail(f"--grid: {e}")
        try:
            put("task", get_task(self.task).name)
            check_grid_fits(mlp.grid_shape(self.grid), get_task(self.task))
        except ValueError as e:
            _fail(f"--task: {e}")
        put("pop_size", spec.pop_size if self.pop_size is None else int(self.pop_size))
        put("generations", spec.generations if self.generations is None else int(self.generations))
        if self.run_ids is not None:
            if self.n_runs is not None:
                _fail("give --runs or --run-ids, not both")
            ids = [int(i) for i in self.run_ids]
            if not ids or min(ids) < 0 or len(set(ids)) != len(ids):
                _fail(f"--run-ids must be distinct non-negative integers, got {list(self.run_ids)}")
            put("run_ids", tuple(sorted(ids)))
            put("n_runs", None)
        else:
            put("n_runs", spec.n_runs if self.n_runs is None else int(self.n_runs))
            if self.n_runs < 1:
                _fail(f"--runs must be >= 1, got {self.n_runs}")
        fixed = spec.p_body  # None: free
        if fixed is not None and self.p_body not in (None, fixed):
            _fail(f"{self.algorithm} fixes the body-mutation probability at {fixed}")
        put("p_body", float(fixed if fixed is not None else
                            P_BODY if self.p_body is None else self.p_body))
        checks = [(self.pop_size >= 1, f"--pop must be >= 1, got {self.pop_size}"),
                  (self.generations >= 1, "--generations must be >= 1 (the initial population counts "
                   f"as one), got {self.generations}"),
                  (0.0 <= self.p_body <= 1.0, f"p_body must lie in [0, 1], got {self.p_body}"),
                  (self.sigma >= 0, f"sigma must be >= 0, got {self.sigma}"),
                  (self.random_injection >= 0,
                   f"--random-injection must be >= 0, got {self.random_injection}"),
                  (self.checkpoint_every >= 1,
                   f"--checkpoint-every must be >= 1, got {self.checkpoint_every}"),
                  (self.precision in PRECISION_NAMES,
                   f"--precision must be one of {', '.join(PRECISION_NAMES)}, got {self.precision!r}"),
                  (self.arch in ARCH_NAMES,
                   f"--arch must be one of {', '.join(ARCH_NAMES)}, got {self.arch!r}")]
        for ok, message in checks:
            if not ok:
                _fail(message)
        self._check_treatment_options(spec)
        if self.learning is not None and not (spec.evolves_brain and not spec.fixed_body):
            _fail(f"--learning applies to {_names(lambda s: s.evolves_brain and not s.fixed_body)} "
                  "only (it trains the controllers of new bodies)")
        if self.budget_episodes is not None:
            put("budget_episodes", int(self.budget_episodes))
            first = self.pop_size * (1 + (self.learning.episodes_per_learner if self.learning is not None
                                          and "random" in self.learning.learn_on else 0))
            if self.budget_episodes < first:
                _fail(f"--budget-episodes must cover the initial population ({first:,} episodes, "
                      f"its learning included), got {self.budget_episodes:,}")

    def _check_treatment_options(self, spec: "AlgorithmSpec"):
        if spec.fixed_body:
            if self.morphology is None:
                _fail(f"{self.algorithm} needs --morphology ID (the fixed body)")
            try:
                viable = is_viable(bodies_from_ids([int(self.morphology)], self.grid))[0]
            except ValueError as e:
                _fail(f"--morphology {self.morphology}: {e}")
            if not viable:
                _fail(f"--morphology {self.morphology} is not a viable body on grid {self.grid} "
                      f"(needs {viability_rule(mlp.grid_shape(self.grid))})")
            object.__setattr__(self, "morphology", int(self.morphology))
        elif self.morphology is not None:
            _fail(f"--morphology applies to {_names(lambda s: s.fixed_body)} only")
        if spec.fitness == LANDSCAPE:
            if self.landscape is None:
                _fail(f"{self.algorithm} needs --landscape DIR (a directory written by `cli.py sweep`)")
            object.__setattr__(self, "landscape", str(self.landscape))
        elif self.landscape is not None or self.updated:
            _fail(f"--landscape and --updated apply to {_names(lambda s: s.fitness == LANDSCAPE)} only")

    @property
    def runs(self) -> tuple[int, ...]:
        """The run indices of this invocation, ascending."""
        return self.run_ids if self.run_ids is not None else tuple(range(self.n_runs))

    @property
    def spec(self) -> "AlgorithmSpec":
        """What the algorithm is (``ALGORITHMS[algorithm]``)."""
        return ALGORITHMS[self.algorithm]

    @property
    def evolves_brain(self) -> bool:
        return self.spec.evolves_brain

    @property
    def n_params(self) -> int:
        """Controller length (0 for morph-only)."""
        return mlp_dims(self.grid, task=self.task).n_params if self.evolves_brain else 0

    @property
    def n_cells(self) -> int:
        """MAP-Elites archive cells (0 for the other algorithms)."""
        if not self.spec.archive:
            return 0
        n_rows, n_cols = mlp.grid_shape(self.grid)
        return n_map_elites_cells(n_rows * n_cols, viability_actuators((n_rows, n_cols)))

    @property
    def episodes_per_generation(self) -> int:
        """Evaluations of each generation after the initial one (which has ``pop_size``): one
        offspring per parent, or per elite (at most ``n_cells``), then the random individuals."""
        return (self.n_cells if self.spec.archive else self.pop_size) + self.random_injection

    def result_fields(self) -> dict:
        """The fields that define a run's records (all but the run selection and layout)."""
        return {k: v for k, v in self.to_dict().items()
                if k not in LAYOUT_FIELDS + ("n_runs", "run_ids")}

    def to_dict(self) -> dict:
        """JSON-ready fields; ``learning`` and ``budget_episodes`` only when set, and ``task``
        only when not Walker-v0, so records made before they existed still describe the same
        invocation (the manifest names the task in every case)."""
        out = dataclasses.asdict(self)
        out["run_ids"] = None if self.run_ids is None else list(self.run_ids)
        if self.task == DEFAULT_TASK:
            del out["task"]
        for key in ("learning", "budget_episodes"):
            if getattr(self, key) is None:
                del out[key]
        if self.learning is not None:
            out["learning"] = self.learning.to_dict()
        return out


# --- variation ----------------------------------------------------------------------------------

def body_mutations(body_ids, grid, rng: np.random.Generator) -> np.ndarray:
    """One uniformly chosen viable one-cell neighbour of each body.

    Args:
        body_ids: int (n,) viable morphology ids.
        grid: "RxC" or (R, C).
        rng: advanced by one ``integers`` draw per body (in order).

    Returns:
        int64 (n,) neighbour ids, each differing from its body in exactly one cell.
    """
    offsets, nbrs = neighbours(np.asarray(body_ids, np.int64), grid)
    counts = np.diff(offsets)
    if len(counts) and counts.min() < 1:  # cannot happen for viable bodies (swap an actuator)
        raise ValueError(f"body {int(np.asarray(body_ids)[counts.argmin()])} has no viable neighbour")
    picks = rng.integers(0, counts) if len(counts) else np.zeros(0, np.int64)
    return nbrs[offsets[:-1] + picks]


def brain_mutations(weights: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """``weights + N(0, sigma^2)`` noise on every weight (float64 (n, W); rows drawn in order)."""
    weights = np.asarray(weights, np.float64)
    noise = rng.standard_normal(weights.shape)
    noise *= sigma
    return noise + weights


def make_offspring(parents: Population, rng: np.random.Generator, *, grid, p_body: float,
                   sigma: float, first_uid: int, body_age_zero: bool = False) -> Population:
    """One offspring per parent, in parent order: a body or a brain mutant.

    Args:
        parents: the parents (with the ages the offspring inherit).
        rng: draws the coins, then the neighbours of the body mutants, then the brain noise.
        grid: "RxC" or (R, C).
        p_body: probability of a body mutation (body iff coin < p_body).
        sigma: brain mutation noise.
        first_uid: uid of the first offspring; the others follow in order.
        body_age_zero: body mutants start at age 0 (MIP) instead of inheriting the age.

    Returns:
        The offspring (fitness NaN, cell -1).
    """
    n = len(parents)
    body = rng.random(n) < p_body
    body_id = parents.body_id.copy()
    body_id[body] = body_mutations(parents.body_id[body], grid, rng)
    weights = parents.weights.copy()
    weights[~body] = brain_mutations(parents.weights[~body], sigma, rng)
    age = np.where(body & body_age_zero, 0, parents.age)
    return Population(uid=first_uid + np.arange(n), parent_uid=parents.uid, body_id=body_id,
                      weights=weights, age=age, mutation=np.where(body, BODY, BRAIN),
                      fitness=np.full(n, np.nan), cell=np.full(n, NO_CELL))


def random_individuals(n: int, rng: np.random.Generator, *, body_choices: np.ndarray | None, grid,
                       n_params: int, first_uid: int, mutation: int = RANDOM,
                       task: str | None = None) -> Population:
    """``n`` individuals with uniformly drawn bodies and freshly initialised controllers.

    Args:
        n: how many.
        rng: draws n body indices, then n controllers (``evo.mlp.init_weights``).
        body_choices: int64 (k,) the bodies to draw from (all viable ids, or one fixed body);
            None on a space too large to enumerate: bodies drawn as EvoGym's ``sample_robot``
            draws them (``voxtaichi.morphology.sample_bodies``).
        grid: "RxC" or (R, C).
        n_params: controller length; 0 draws no controller.
        first_uid: uid of the first; the others follow.
        mutation: INITIAL or RANDOM.
        task: the task's name (sizes the controllers; default Walker-v0).
    """
    if body_choices is None:
        body_id = morphology_ids(sample_bodies(mlp.grid_shape(grid), n, rng)) if n else np.zeros(0, np.int64)
    else:
        body_id = body_choices[rng.integers(0, len(body_choices), n)]
    weights = mlp.init_weights(rng, n, grid, task=task) if n_params else np.zeros((n, 0))
    return Population(uid=first_uid + np.arange(n), parent_uid=np.full(n, NO_PARENT),
                      body_id=body_id, weights=weights, age=np.zeros(n, np.int64),
                      mutation=np.full(n, mutation), fitness=np.full(n, np.nan),
                      cell=np.full(n, NO_CELL))


# --- state --------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False, kw_only=True)
class CooptState(OptimizerState):
    """Everything that changes during one run (saved as a checkpoint in this field order).

    Attributes:
        run: the run index.
        generation: the next generation to ask (0 before the initial individuals are told).
        next_uid: uid of the next individual created.
        ask_id: number of asks so far (the id of the latest).
        rng_state: uint64 (6,), the run's packed PCG64 state.
        population: AFPO/MIP: the population in selection order; MAP-Elites: the elites in
            cell order. During an ask/tell pair: with the ages the pool will have.
        pending: the latest ask's candidates while not yet told, else None.
    """

    run: int
    generation: int
    next_uid: int
    ask_id: int = 0
    rng_state: np.ndarray
    population: Population
    pending: Candidates | None = None


def _champion_index(population: Population) -> int:
    fitness = np.where(np.isnan(population.fitness), -np.inf, population.fitness)
    return int(np.argmax(fitness))


def body_choices(config: CooptConfig) -> np.ndarray:
    """int64 (k,) bodies random individuals are drawn from: the fixed one, or every viable one
    (None where the space is too large to enumerate: they are sampled)."""
    if config.spec.fixed_body:
        return np.array([config.morphology], np.int64)
    if not enumerable(config.grid):
        return None
    return enumerate_viable(mlp.grid_shape(config.grid))


class CoOptimizer(Optimizer):
    """Shared machinery of the co-optimizers: configuration, variation, the pool.

    Candidates are ``Candidates.of`` individuals (K,); the tell's fitness is float (K,),
    fitness[i] answering candidate i. Metrics: ``pool`` (the Population selection saw, in pool
    order: parents or elites first, then the candidates), ``selected`` bool (K_pool,) (kept
    after this selection), ``n_incumbents`` (leading pool members that were parents or
    elites) and ``best_fitness`` (the champion's).

    Subclasses define ``select`` (the selection rule, on arrays, which the analyses also use to
    replay a recorded selection with other fitness values) and may set cells (``_with_cells``)
    and ``body_age_zero``.

    Args:
        config: the invocation's configuration (its algorithm's spec names the subclass).
    """

    body_age_zero = False  # body mutants start at age 0 (MIP)
    archive = False  # the population is an archive of cells (MAP-Elites)
    n_cells = 0  # its cells

    def __init__(self, config: CooptConfig):
        self.config = config
        self.grid = mlp.grid_shape(config.grid)
        self.n_params = config.n_params
        self.body_choices = body_choices(config)

    def init(self, run: int) -> CooptState:
        """The state of run ``run`` before its initial individuals are asked."""
        rng_state = read_only(pack_rng(keyed_rng(self.config.seed, run)))
        return CooptState(run=int(run), generation=0, population=Population.empty(self.n_params),
                          next_uid=0, rng_state=rng_state)

    def _ask(self, state: CooptState) -> tuple[Candidates, CooptState]:
        """Generation 0: ``pop_size`` initial random individuals. Later: every parent's
        (elite's) age grows by one, then one offspring per parent in population order, then
        ``random_injection`` random individuals; the state holds the parents with their
        grown ages."""
        cfg, rng = self.config, unpack_rng(state.rng_state)
        uid = state.next_uid
        if state.generation == 0:
            parents = state.population
            new = random_individuals(cfg.pop_size, rng, body_choices=self.body_choices,
                                     grid=self.grid, n_params=self.n_params, first_uid=uid,
                                     mutation=INITIAL, task=cfg.task)
        else:
            parents = state.population.replace(age=state.population.age + 1)
            offspring = make_offspring(parents, rng, grid=self.grid, p_body=cfg.p_body,
                                       sigma=cfg.sigma, first_uid=uid,
                                       body_age_zero=self.body_age_zero)
            randoms = random_individuals(cfg.random_injection, rng, body_choices=self.body_choices,
                                         grid=self.grid, n_params=self.n_params,
                                         first_uid=uid + len(offspring), task=cfg.task)
            new = Population.concat(offspring, randoms)
        new = self._with_cells(new)
        rng_state = read_only(pack_rng(rng))
        return Candidates.of(new), dataclasses.replace(state, population=parents,
                                                       next_uid=uid + len(new),
                                                       rng_state=rng_state)

    def _tell(self, state: CooptState, fitness: np.ndarray) -> tuple[CooptState, dict]:
        """Selects the next population (archive) from the parents and the evaluated candidates."""
        parents = state.population
        pool = Population.concat(parents, state.pending.individuals.replace(fitness=fitness))
        survivors, selected = self._pool_selection(pool, len(parents))
        population = pool.take(survivors)
        metrics = {"pool": pool, "selected": selected, "n_incumbents": len(parents),
                   "best_fitness": float(population.fitness[_champion_index(population)])}
        return dataclasses.replace(state, population=population), metrics

    def champion(self, state: CooptState) -> Population:
        """The run's best individual so far (first of the fittest; NaN never), one row."""
        if not len(state.population):
            raise ValueError(f"run {state.run} has no population yet")
        return state.population.take([_champion_index(state.population)])

    def _with_cells(self, individuals: Population) -> Population:
        return individuals

    def _pool_selection(self, pool: Population, n_incumbents: int
                        ) -> tuple[np.ndarray, np.ndarray]:
        """The survivors (pool indices, in the next population's order) and the selected mask."""
        survivors = self.select(pool.fitness, pool.age, pool.cell, n_keep=self.config.pop_size,
                                n_incumbents=n_incumbents, n_cells=self.n_cells)
        return survivors, selected_mask(survivors, len(pool))

    @staticmethod
    def select(fitness, age, cell, *, n_keep: int, n_incumbents: int, n_cells: int) -> np.ndarray:
        """The pool members kept (indices, in the next population's order).

        Args:
            fitness, age, cell: the pool's, in pool order (incumbents first).
            n_keep: survivors of a population of fixed size.
            n_incumbents: leading pool members that were parents or elites.
            n_cells: archive cells (an archive's rule).
        """
        raise NotImplementedError


class AgeFitnessPareto(CoOptimizer):
    """AFPO as the authors' co-optimization code runs it.

    Used for afpo, morph-only (bodies alone) and control-only (body fixed). Survivors are
    ``coopt_select(fitness, age, pop_size)`` of the pool, kept in that order.
    """

    @staticmethod
    def select(fitness, age, cell, *, n_keep, n_incumbents, n_cells):
        return coopt_select(fitness, age, n_keep)


class MIP(AgeFitnessPareto):
    """Morphological innovation protection: AFPO in which a body mutant starts at age 0."""

    body_age_zero = True


class MapElites(CoOptimizer):
    """MAP-Elites over (actuator voxels, passive voxels): in-order, strict-replacement insertion.

    The elites are kept in cell order; the pool of a generation is the elites, then the
    offspring, then the random individuals, inserted by ``map_elites_select``.
    """

    archive = True

    def __init__(self, config: CooptConfig):
        super().__init__(config)
        self.n_cells = config.n_cells
        self.n_grid_cells = self.grid[0] * self.grid[1]

    def cells(self, body_ids) -> np.ndarray:
        """Archive cell id of each body, int64 (n,)."""
        counts = count_materials(bodies_from_ids(np.asarray(body_ids, np.int64), self.grid))
        return map_elites_cell(counts["n_active"], counts["n_passive"], self.n_grid_cells,
                               viability_actuators(self.grid))

    def _with_cells(self, individuals):
        return individuals.replace(cell=self.cells(individuals.body_id))

    @staticmethod
    def select(fitness, age, cell, *, n_keep, n_incumbents, n_cells):
        occupant = map_elites_select(cell, fitness, n_cells, n_incumbents)
        return occupant[occupant >= 0]


# --- the algorithms -----------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class AlgorithmSpec:
    """What an algorithm name stands for.

    Attributes:
        name: the name (``coopt NAME``, and the records' ``algorithm``).
        optimizer: the ``CoOptimizer`` subclass that runs it.
        pop_size, generations, n_runs: the paper's settings (its table and treatments).
        fitness: ``SIMULATED`` (episodes of body and controller) or ``LANDSCAPE`` (a sweep's
            fitness of the body looked up: its controller was trained there, so only bodies
            evolve; needs ``--landscape``).
        p_body: the body-mutation probability it fixes (1: body mutants only, 0: brain
            mutants only), or None (free, default ``P_BODY``).
        fixed_body: evolves controllers for one given body (needs ``--morphology``).
        label: its name in figures and sentences.
        summary: one line on what it is (its command's help).
        color: its colour in every figure (Okabe-Ito, as the authors' plots).
    """

    name: str
    optimizer: type[CoOptimizer]
    pop_size: int
    generations: int
    n_runs: int
    fitness: str = SIMULATED
    p_body: float | None = None
    fixed_body: bool = False
    label: str = ""
    color: str = "0.4"
    summary: str = ""

    @property
    def co_optimizes(self) -> bool:
        """Whether it evolves bodies and brains together (not one of the two treatments): its
        observed fitness updates the landscape, and the analyses compare it with the treatments."""
        return self.fitness == SIMULATED and not self.fixed_body and self.p_body is None

    @property
    def evolves_brain(self) -> bool:
        """Whether individuals carry controllers (not with landscape fitness)."""
        return self.fitness == SIMULATED

    @property
    def archive(self) -> bool:
        """Whether the population is a MAP-Elites archive: per generation one offspring per
        elite, so its episode count is an upper bound."""
        return self.optimizer.archive


ALGORITHMS = {s.name: s for s in [
    AlgorithmSpec("afpo", AgeFitnessPareto, 20, 10_000, 100, label="AFPO", color="#0072B2",
                  summary="Age-fitness Pareto optimisation of bodies and brains (the authors' "
                          "co-optimization rule)."),
    AlgorithmSpec("mip", MIP, 20, 10_000, 100, label="MIP", color="#D55E00",
                  summary="Morphological innovation protection: AFPO in which a body mutant "
                          "starts at age 0."),
    AlgorithmSpec("map-elites", MapElites, 20, 10_000, 100, label="MAP-Elites", color="#009E73",
                  summary="MAP-Elites over (actuator voxels, passive voxels): 28 cells on 3x3."),
    AlgorithmSpec("morph-only", AgeFitnessPareto, 10, 1_000, 100, fitness=LANDSCAPE, p_body=1.0,
                  label="morphology-only", color="#CC79A7"),
    AlgorithmSpec("control-only", AgeFitnessPareto, 10, 10_000, 10, p_body=0.0, fixed_body=True,
                  label="control-only", color="#E69F00"),
]}
"""Every co-optimization algorithm by name, in the paper's order."""

PRESENTATION_ORDER = ("afpo", "map-elites", "mip", "morph-only", "control-only")
"""The order in which the analyses, tables and figures present the algorithms."""
assert set(PRESENTATION_ORDER) == set(ALGORITHMS)


def presented(which=lambda spec: True) -> tuple[str, ...]:
    """The algorithms whose spec satisfies ``which``, in the analyses' order."""
    return tuple(name for name in PRESENTATION_ORDER if which(ALGORITHMS[name]))


CO_OPTIMIZERS = presented(lambda spec: spec.co_optimizes)
"""The co-optimizers proper (afpo, map-elites, mip), in the analyses' order."""


def algorithm_spec(name: str) -> AlgorithmSpec:
    """The spec of algorithm ``name``.

    Raises:
        CooptConfigError: if no algorithm has that name.
    """
    if name not in ALGORITHMS:
        _fail(f"unknown algorithm {name!r}; choose one of {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


def _names(has) -> str:
    return " and ".join(name for name, spec in ALGORITHMS.items() if has(spec))


def make_optimizer(config: CooptConfig) -> CoOptimizer:
    """The co-optimizer of ``config.algorithm``."""
    return config.spec.optimizer(config)
