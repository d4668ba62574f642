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
* **MIP**: AFPO in which a body-mutation offspring starts at age 0.
* **MAP-Elites** (``MapElites``): an archive over (actuator voxels, passive voxels),
  ``evo.selection.map_elites_cell``, 28 cells for 3x3, kept in cell order. It starts by
  inserting ``pop_size`` random individuals; each generation every elite (cell order) makes
  one offspring, ``random_injection`` random individuals follow, and all are inserted in that
  order by ``evo.selection.map_elites_select`` (empty cell, or strictly fitter than the
  current occupant). Ages grow and are inherited as in AFPO but never used.
* **morph-only**: AFPO over bodies alone (every offspring a body mutant, no controller), the
  fitness read from a landscape. **control-only**: AFPO with the body fixed (every offspring
  a brain mutant; a random individual is a fresh controller on that body).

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
from evo.optimizer import AskTellError, check_answers
from evo.population import (BODY, BRAIN, INITIAL, NO_CELL, NO_PARENT, RANDOM, Population,
                            read_only)
from evo.rng import keyed_rng, pack_rng, unpack_rng
from evo.selection import (coopt_select, map_elites_cell, map_elites_select,
                           n_map_elites_cells, selected_mask)
from voxtaichi.morphology import (bodies_from_ids, count_materials, enumerate_viable, is_viable,
                                  neighbours)

ALGORITHMS = ("afpo", "mip", "map-elites", "morph-only", "control-only")
PRECISIONS = ("f64", "f32")
ARCHS = ("cpu", "cuda", "vulkan", "metal", "gpu")  # voxtaichi.runtime's (not imported: it starts Taichi)

# per algorithm: (pop_size, generations, n_runs) of the paper (its table and treatments)
DEFAULTS = {"afpo": (20, 10_000, 100), "mip": (20, 10_000, 100), "map-elites": (20, 10_000, 100),
            "morph-only": (10, 1_000, 100), "control-only": (10, 10_000, 10)}
LAYOUT_FIELDS = ("checkpoint_every",)  # never change any record


class CooptConfigError(ValueError):
    """A co-optimization option is invalid, or an output directory holds another configuration."""


def _fail(message: str):
    raise CooptConfigError(message)


@dataclasses.dataclass(frozen=True)
class CooptConfig:
    """Configuration of one co-optimization invocation (every run of it).

    Attributes:
        algorithm: one of ``ALGORITHMS``.
        grid: body grid, "RxC" (stored canonically, e.g. "3x3").
        pop_size: AFPO population, or the MAP-Elites initial individuals (None: the
            algorithm's default, ``DEFAULTS``).
        generations: generations evaluated, the initial population's included, as the
            sweep counts them (None: default).
        n_runs: runs 0..n_runs-1 (None: default); exclusive with ``run_ids``.
        run_ids: explicit run indices (sorted, unique).
        seed: run r draws from SeedSequence([seed, r]).
        p_body: probability of a body mutation (fixed to 1 for morph-only, 0 for control-only).
        sigma: brain mutation noise standard deviation.
        random_injection: random individuals added each generation.
        morphology: the fixed body of control-only.
        landscape: landscape directory of morph-only.
        updated: morph-only reads the landscape's ``updated_fitness`` instead of ``best_fitness``.
        precision, arch: simulator settings, passed to the evaluator.
        checkpoint_every: generations between pool chunks and checkpoints (no effect on records).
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
    checkpoint_every: int = 100

    def __post_init__(self):
        put = functools.partial(object.__setattr__, self)
        if self.algorithm not in ALGORITHMS:
            _fail(f"unknown algorithm {self.algorithm!r}; choose one of {', '.join(ALGORITHMS)}")
        try:
            put("grid", mlp.grid_name(self.grid))
        except ValueError as e:
            _fail(f"--grid: {e}")
        pop, generations, runs = DEFAULTS[self.algorithm]
        put("pop_size", pop if self.pop_size is None else int(self.pop_size))
        put("generations", generations if self.generations is None else int(self.generations))
        if self.run_ids is not None:
            if self.n_runs is not None:
                _fail("give --runs or --run-ids, not both")
            ids = [int(i) for i in self.run_ids]
            if not ids or min(ids) < 0 or len(set(ids)) != len(ids):
                _fail(f"--run-ids must be distinct non-negative integers, got {list(self.run_ids)}")
            put("run_ids", tuple(sorted(ids)))
            put("n_runs", None)
        else:
            put("n_runs", runs if self.n_runs is None else int(self.n_runs))
            if self.n_runs < 1:
                _fail(f"--runs must be >= 1, got {self.n_runs}")
        fixed = {"morph-only": 1.0, "control-only": 0.0}.get(self.algorithm)
        if fixed is not None and self.p_body not in (None, fixed):
            _fail(f"{self.algorithm} fixes the body-mutation probability at {fixed}")
        put("p_body", float(fixed if fixed is not None else
                            0.5 if self.p_body is None else self.p_body))
        checks = [(self.pop_size >= 1, f"--pop must be >= 1, got {self.pop_size}"),
                  (self.generations >= 1, f"--generations must be >= 1 (the initial population counts as one), got {self.generations}"),
                  (0.0 <= self.p_body <= 1.0, f"p_body must lie in [0, 1], got {self.p_body}"),
                  (self.sigma >= 0, f"sigma must be >= 0, got {self.sigma}"),
                  (self.random_injection >= 0,
                   f"--random-injection must be >= 0, got {self.random_injection}"),
                  (self.checkpoint_every >= 1,
                   f"--checkpoint-every must be >= 1, got {self.checkpoint_every}"),
                  (self.precision in PRECISIONS,
                   f"--precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}"),
                  (self.arch in ARCHS,
                   f"--arch must be one of {', '.join(ARCHS)}, got {self.arch!r}")]
        for ok, message in checks:
            if not ok:
                _fail(message)
        self._check_treatment_options()

    def _check_treatment_options(self):
        if self.algorithm == "control-only":
            if self.morphology is None:
                _fail("control-only needs --morphology ID (the fixed body)")
            try:
                viable = is_viable(bodies_from_ids([int(self.morphology)], self.grid))[0]
            except ValueError as e:
                _fail(f"--morphology {self.morphology}: {e}")
            if not viable:
                _fail(f"--morphology {self.morphology} is not a viable body on grid {self.grid} "
                      "(needs 4-connected voxels and >= 3 actuators)")
            object.__setattr__(self, "morphology", int(self.morphology))
        elif self.morphology is not None:
            _fail("--morphology applies to control-only only")
        if self.algorithm == "morph-only":
            if self.landscape is None:
                _fail("morph-only needs --landscape DIR (a directory written by `cli.py sweep`)")
            object.__setattr__(self, "landscape", str(self.landscape))
        elif self.landscape is not None or self.updated:
            _fail("--landscape and --updated apply to morph-only only")

    @property
    def runs(self) -> tuple[int, ...]:
        """The run indices of this invocation, ascending."""
        return self.run_ids if self.run_ids is not None else tuple(range(self.n_runs))

    @property
    def evolves_brain(self) -> bool:
        return self.algorithm != "morph-only"

    @property
    def n_params(self) -> int:
        """Controller length (0 for morph-only)."""
        return mlp.mlp_dims(self.grid).n_params if self.evolves_brain else 0

    @property
    def n_cells(self) -> int:
        """MAP-Elites archive cells (0 for the other algorithms)."""
        if self.algorithm != "map-elites":
            return 0
        n_rows, n_cols = mlp.grid_shape(self.grid)
        return n_map_elites_cells(n_rows * n_cols)

    def result_fields(self) -> dict:
        """The fields that define a run's records (all but the run selection and layout)."""
        return {k: v for k, v in self.to_dict().items()
                if k not in LAYOUT_FIELDS + ("n_runs", "run_ids")}

    def to_dict(self) -> dict:
        """JSON-ready fields."""
        out = dataclasses.asdict(self)
        out["run_ids"] = None if self.run_ids is None else list(self.run_ids)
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


def random_individuals(n: int, rng: np.random.Generator, *, body_choices: np.ndarray, grid,
                       n_params: int, first_uid: int, mutation: int = RANDOM) -> Population:
    """``n`` individuals with uniformly drawn bodies and freshly initialised controllers.

    Args:
        n: how many.
        rng: draws n body indices, then n controllers (``evo.mlp.init_weights``).
        body_choices: int64 (k,) the bodies to draw from (all viable ids, or one fixed body).
        grid: "RxC" or (R, C).
        n_params: controller length; 0 draws no controller.
        first_uid: uid of the first; the others follow.
        mutation: INITIAL or RANDOM.
    """
    body_id = body_choices[rng.integers(0, len(body_choices), n)]
    weights = mlp.init_weights(rng, n, grid) if n_params else np.zeros((n, 0))
    return Population(uid=first_uid + np.arange(n), parent_uid=np.full(n, NO_PARENT),
                      body_id=body_id, weights=weights, age=np.zeros(n, np.int64),
                      mutation=np.full(n, mutation), fitness=np.full(n, np.nan),
                      cell=np.full(n, NO_CELL))


# --- state --------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class CooptState:
    """Everything that changes during one run.

    Attributes:
        run: the run index.
        generation: the next generation to ask (0 before the initial individuals are told).
        population: AFPO/MIP: the population in selection order; MAP-Elites: the elites in
            cell order. During an ask/tell pair: with the ages the pool will have.
        next_uid: uid of the next individual created.
        rng_state: uint64 (6,), the run's packed PCG64 state.
        ask_id: number of asks so far (the id of the latest).
        pending: the latest ask's candidates while not yet told, else None.
    """

    run: int
    generation: int
    population: Population
    next_uid: int
    rng_state: np.ndarray
    ask_id: int = 0
    pending: "Candidates | None" = None

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The state (between generations) as named arrays, for a checkpoint."""
        if self.pending is not None:
            raise ValueError("a state with an unanswered ask() cannot be checkpointed")
        out = {"run": np.int64(self.run), "generation": np.int64(self.generation),
               "next_uid": np.int64(self.next_uid), "ask_id": np.int64(self.ask_id),
               "rng_state": self.rng_state}
        out.update({f"population.{k}": v for k, v in self.population.arrays().items()})
        return out

    @classmethod
    def from_arrays(cls, arrays) -> "CooptState":
        """Inverse of ``to_arrays``.

        Raises:
            KeyError: if a field is missing.
        """
        population = Population.from_arrays({k.split(".", 1)[1]: v for k, v in arrays.items()
                                             if k.startswith("population.")})
        rng_state = read_only(np.array(arrays["rng_state"], np.uint64))
        return cls(run=int(arrays["run"]), generation=int(arrays["generation"]),
                   population=population, next_uid=int(arrays["next_uid"]),
                   rng_state=rng_state, ask_id=int(arrays["ask_id"]))


@dataclasses.dataclass(frozen=True, eq=False)
class Candidates:
    """Individuals asked for evaluation.

    Attributes:
        individuals: the candidates (fitness NaN); row i is to be evaluated as body
            ``body_id[i]`` driven by ``weights[i]``.
        run: the run that asked.
        generation: the generation asked.
        ask_id: equals the asking state's ``ask_id``.
    """

    individuals: Population
    run: int
    generation: int
    ask_id: int

    def __len__(self) -> int:
        return len(self.individuals)


def _champion_index(population: Population) -> int:
    fitness = np.where(np.isnan(population.fitness), -np.inf, population.fitness)
    return int(np.argmax(fitness))


class CoOptimizer:
    """Shared machinery of the co-optimizers: configuration, variation, the ask/tell checks.

    Subclasses define ``_pool_selection(pool, n_incumbents)`` (the survivors, in the order of
    the next population, and the selected mask) and how offspring ages and cells are set.

    Args:
        config: the invocation's configuration (its algorithm decides the subclass).
    """

    body_age_zero = False

    def __init__(self, config: CooptConfig):
        self.config = config
        self.grid = mlp.grid_shape(config.grid)
        self.n_params = config.n_params
        if config.algorithm == "control-only":
            self.body_choices = np.array([config.morphology], np.int64)
        else:
            self.body_choices = enumerate_viable(self.grid)

    def init(self, run: int) -> CooptState:
        """The state of run ``run`` before its initial individuals are asked."""
        rng_state = read_only(pack_rng(keyed_rng(self.config.seed, run)))
        return CooptState(run=int(run), generation=0, population=Population.empty(self.n_params),
                          next_uid=0, rng_state=rng_state)

    def done(self, state: CooptState) -> bool:
        """Whether all ``generations`` generations (the initial one first) have been told."""
        return state.generation >= self.config.generations

    def ask(self, state: CooptState) -> tuple[Candidates, CooptState]:
        """The next candidates; a pure function of ``state``.

        Generation 0 asks for ``pop_size`` initial random individuals. Every later generation
        first grows each parent's (elite's) age by one, then asks for one offspring per parent
        in population order followed by ``random_injection`` random individuals.

        Returns:
            (candidates, state): the state holds the parents with their grown ages and
            expects a ``tell`` with exactly these candidates.

        Raises:
            AskTellError: if the state has an unanswered ask, or the run is done.
        """
        if state.pending is not None:
            raise AskTellError("ask() on a state whose last ask() has not been told")
        if self.done(state):
            raise AskTellError(f"run {state.run} is done ({self.config.generations} generations)")
        cfg, rng = self.config, unpack_rng(state.rng_state)
        uid = state.next_uid
        if state.generation == 0:
            parents = state.population
            new = random_individuals(cfg.pop_size, rng, body_choices=self.body_choices,
                                     grid=self.grid, n_params=self.n_params, first_uid=uid,
                                     mutation=INITIAL)
        else:
            parents = state.population.replace(age=state.population.age + 1)
            offspring = make_offspring(parents, rng, grid=self.grid, p_body=cfg.p_body,
                                       sigma=cfg.sigma, first_uid=uid,
                                       body_age_zero=self.body_age_zero)
            randoms = random_individuals(cfg.random_injection, rng, body_choices=self.body_choices,
                                         grid=self.grid, n_params=self.n_params,
                                         first_uid=uid + len(offspring))
            new = Population.concat(offspring, randoms)
        new = self._with_cells(new)
        ask_id = state.ask_id + 1
        cands = Candidates(individuals=new, run=state.run, generation=state.generation,
                           ask_id=ask_id)
        rng_state = read_only(pack_rng(rng))
        return cands, dataclasses.replace(state, population=parents, next_uid=uid + len(new),
                                          rng_state=rng_state, ask_id=ask_id, pending=cands)

    def tell(self, state: CooptState, candidates: Candidates, fitness
             ) -> tuple[CooptState, dict]:
        """Selects the next population (archive) from the pool.

        Args:
            state: the state returned by the ask that produced ``candidates``.
            candidates: that ask's candidates.
            fitness: float (K,); fitness[i] answers candidate i; NaN = failed (never preferred).

        Returns:
            (state, metrics): metrics has ``generation`` (the generation told), ``pool``
            (the Population selection saw, in pool order: parents or elites first, then the
            candidates), ``selected`` bool (K_pool,) (kept after this selection),
            ``n_incumbents`` (leading pool members that were parents or elites) and
            ``best_fitness`` (the champion's).

        Raises:
            AskTellError: if ``candidates`` is not the latest ask of ``state`` or fitness has
                the wrong length.
        """
        fitness = np.asarray(fitness, np.float64).reshape(-1)
        pending = state.pending
        check_answers(None if pending is None else pending.ask_id,
                      getattr(candidates, "ask_id", None), 0 if pending is None else len(pending),
                      len(fitness))
        if candidates is not pending and not np.array_equal(candidates.individuals.uid,
                                                            pending.individuals.uid):
            raise AskTellError("tell() got candidates that differ from the latest ask()'s")
        parents = state.population
        pool = Population.concat(parents, pending.individuals.replace(fitness=fitness))
        survivors, selected = self._pool_selection(pool, len(parents))
        population = pool.take(survivors)
        new_state = dataclasses.replace(state, generation=state.generation + 1,
                                        population=population, pending=None)
        metrics = {"generation": state.generation, "pool": pool, "selected": selected,
                   "n_incumbents": len(parents),
                   "best_fitness": float(population.fitness[_champion_index(population)])}
        return new_state, metrics

    def champion(self, state: CooptState) -> Population:
        """The run's best individual so far (first of the fittest; NaN never), one row."""
        if not len(state.population):
            raise ValueError(f"run {state.run} has no population yet")
        return state.population.take([_champion_index(state.population)])

    def _with_cells(self, individuals: Population) -> Population:
        return individuals

    def _pool_selection(self, pool: Population, n_incumbents: int
                        ) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


class AgeFitnessPareto(CoOptimizer):
    """AFPO as the authors' co-optimization code runs it; MIP with ``body_age_zero``.

    Used for afpo, mip, morph-only (bodies alone) and control-only (body fixed). Survivors are
    ``coopt_select(fitness, age, pop_size)`` of the pool, kept in that order.
    """

    def __init__(self, config: CooptConfig):
        super().__init__(config)
        self.body_age_zero = config.algorithm == "mip"

    def _pool_selection(self, pool, n_incumbents):
        survivors = coopt_select(pool.fitness, pool.age, self.config.pop_size)
        return survivors, selected_mask(survivors, len(pool))


class MapElites(CoOptimizer):
    """MAP-Elites over (actuator voxels, passive voxels): in-order, strict-replacement insertion.

    The elites are kept in cell order; the pool of a generation is the elites, then the
    offspring, then the random individuals, inserted by ``map_elites_select``.
    """

    def __init__(self, config: CooptConfig):
        super().__init__(config)
        self.n_cells = config.n_cells
        self.n_grid_cells = self.grid[0] * self.grid[1]

    def cells(self, body_ids) -> np.ndarray:
        """Archive cell id of each body, int64 (n,)."""
        counts = count_materials(bodies_from_ids(np.asarray(body_ids, np.int64), self.grid))
        return map_elites_cell(counts["n_active"], counts["n_passive"], self.n_grid_cells)

    def _with_cells(self, individuals):
        return individuals.replace(cell=self.cells(individuals.body_id))

    def _pool_selection(self, pool, n_incumbents):
        occupant = map_elites_select(pool.cell, pool.fitness, self.n_cells, n_incumbents)
        return occupant[occupant >= 0], selected_mask(occupant, len(pool))


def make_optimizer(config: CooptConfig) -> CoOptimizer:
    """The co-optimizer of ``config.algorithm``."""
    return MapElites(config) if config.algorithm == "map-elites" else AgeFitnessPareto(config)
