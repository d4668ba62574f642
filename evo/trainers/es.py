"""An evolution-strategy controller trainer for the landscape: PGPE from evotorch, per body.

The paper's 300 AFPO generations rank the best bodies poorly (good bodies need more
controller optimisation). This trainer is the named alternative (``sweep --trainer pgpe``)
on the same per-body network and the same episode budget: generation 0 evaluates
``pop_size`` samples; every later generation ``pop_size`` samples plus the current centre
(20 + 299 * 21 = 6,299 episodes with the defaults, as AFPO). The reported fitness is the
best evaluated so far, and the curve has one value per generation, as AFPO's.

The search update is evotorch's functional PGPE (``pgpe_tell``: centred ranks, ClipUp,
adaptive standard deviations). Sampling is done here, symmetric pairs drawn from each body's
own PCG64 stream, because evotorch samples from torch's global generator, which would make
a body's run depend on its batch neighbours. Only the weights of the body's own network are
searched: the others are never perturbed and stay 0.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from evo import mlp
from evo.optimizer import Candidates, Optimizer
from evo.population import read_only
from evo.rng import keyed_rng, pack_rng, unpack_rng
from evo.trainers.afpo import TrainerState, morphology_rng
from voxtaichi.mlp import HIDDEN_DIM, mlp_dims
from voxtaichi.morphology import bodies_from_ids

TRAINER_NAME = "pgpe"
TRAINER_VERSION = 1


@dataclasses.dataclass(frozen=True)
class ESConfig:
    """PGPE settings.

    Attributes:
        pop_size: samples per generation (even: symmetric pairs).
        generations: generations including the first (the centre is evaluated from the
            second on), so the episode budget equals AFPO's with the same numbers.
        stdev_init: initial standard deviation of every searched weight (AFPO's sigma).
        center_lr: ClipUp step size of the centre.
        max_speed: ClipUp's maximum speed.
        stdev_lr: learning rate of the standard deviations.
        stdev_max_change: largest relative change of a standard deviation per generation.
        hidden_dim: controller hidden width.
    """

    pop_size: int = 20
    generations: int = 300
    stdev_init: float = 0.1
    center_lr: float = 0.075
    max_speed: float = 0.15
    stdev_lr: float = 0.1
    stdev_max_change: float = 0.2
    hidden_dim: int = HIDDEN_DIM

    def __post_init__(self):
        if self.pop_size < 2 or self.pop_size % 2 or self.generations < 1:
            raise ValueError(f"invalid ESConfig {self}: need an even pop_size >= 2 and "
                             "generations >= 1")
        if not (self.stdev_init > 0 and self.center_lr > 0 and self.max_speed > 0):
            raise ValueError(f"invalid ESConfig {self}: stdev_init, center_lr and max_speed must be > 0")

    @property
    def episodes_per_morphology(self) -> int:
        """pop_size + (generations - 1) * (pop_size + 1): the samples and the centres."""
        return self.pop_size + (self.generations - 1) * (self.pop_size + 1)

    def make(self, grid, task: str | None = None) -> "PGPE":
        """The trainer these settings configure, for controllers of `task` (default Walker-v0)."""
        return PGPE(grid, self, task=task)

    def manifest_entry(self) -> dict:
        """How a landscape manifest names this trainer, with the settings the sweep does not hold."""
        settings = {k: v for k, v in dataclasses.asdict(self).items()
                    if k not in ("pop_size", "generations", "stdev_init")}
        return {"name": TRAINER_NAME, "version": TRAINER_VERSION, "settings": settings}


@dataclasses.dataclass(frozen=True, kw_only=True)
class ESState(TrainerState):
    """M PGPE searches.

    Attributes:
        searches: M evotorch PGPEState objects (centre, ClipUp velocity, standard deviations).
        mask: bool (M, W), the weights of each body's own network.
        best_weights: float64 (M, W), the best evaluated controller so far.
        best_fitness: float64 (M,), its fitness (-inf before generation 0 is told).
    """

    searches: tuple
    mask: np.ndarray
    best_weights: np.ndarray
    best_fitness: np.ndarray

    def to_arrays(self) -> dict[str, np.ndarray]:
        """``TrainerState.to_arrays`` plus each search's tensors, stacked over bodies."""
        arrays = super().to_arrays()
        for name, get, _ in _SEARCH_TENSORS:
            arrays[f"search.{name}"] = np.stack([get(s).numpy() for s in self.searches])
        return arrays

    def restored(self, arrays) -> "ESState":
        """``TrainerState.restored``, the searches' tensors included."""
        torch, _ = _torch()
        state = super().restored(arrays)
        searches = list(state.searches)
        for name, _, put in _SEARCH_TENSORS:
            key = f"search.{name}"
            if key not in arrays or len(arrays[key]) != len(searches):
                raise ValueError(f"the saved trainer state lacks {key!r} for {len(searches)} bodies")
            searches = [put(s, torch.from_numpy(np.array(v, np.float64))) for s, v in
                        zip(searches, arrays[key])]
        return dataclasses.replace(state, searches=tuple(searches))


def _search_tensor(name: str, inner: bool):
    """(name, get, put) of one tensor of an evotorch PGPEState (inner: of its optimizer state)."""
    if inner:
        return (f"optimizer_state.{name}", lambda s: getattr(s.optimizer_state, name),
                lambda s, v: s._replace(optimizer_state=s.optimizer_state._replace(**{name: v})))
    return name, lambda s: getattr(s, name), lambda s, v: s._replace(**{name: v})


# what changes in a search, or could: the rest (strings, flags) follows from ESConfig
_SEARCH_TENSORS = tuple(
    [_search_tensor(n, False) for n in ("stdev", "stdev_learning_rate", "stdev_min", "stdev_max",
                                         "stdev_max_change")]
    + [_search_tensor(n, True) for n in ("center", "velocity", "center_learning_rate", "momentum",
                                          "max_speed")])


def _torch():
    import torch
    import evotorch.algorithms.functional as functional

    return torch, functional


class PGPE(Optimizer):
    """PGPE controller trainer for fixed bodies (candidates, fitness and metrics as
    ``evo.trainers.afpo.AFPO``'s, ``best_fitness`` being the best evaluated so far)."""

    name = TRAINER_NAME
    version = TRAINER_VERSION

    def __init__(self, grid, config: ESConfig = ESConfig(), task: str | None = None):
        self.grid = mlp.grid_shape(grid)
        self.config = config
        self.task = task
        self.dims = mlp_dims(self.grid, config.hidden_dim, task)

    def init(self, morphology_ids, seed: int, bodies=None, centers=None, keys=None) -> ESState:
        """Starts one search per body, centred on an nn.Linear-initialised controller.

        Args as ``evo.trainers.afpo.AFPO.init``, and for searches that start from given
        controllers (lifetime learning, ``evo.coopt.learning``):
            centers: float64 (M, W), the starting centres instead of random ones.
            keys: int (M, k), each search's stream ``keyed_rng(seed, *keys[m])`` instead of
                ``morphology_rng(seed, morphology_ids[m])`` (two searches of one body differ).
        """
        torch, functional = _torch()
        cfg = self.config
        ids = np.asarray(morphology_ids, np.int64).reshape(-1)
        bodies = bodies_from_ids(ids, self.grid) if bodies is None else np.asarray(bodies)
        searches, masks, rng_state = [], [], []
        for m, (morphology_id, body) in enumerate(zip(ids, bodies)):
            rng = morphology_rng(seed, morphology_id) if keys is None else keyed_rng(seed, *keys[m])
            bound = mlp.body_init_bounds(body, cfg.hidden_dim, self.task)
            center = rng.uniform(-bound, bound) if centers is None else np.array(centers[m], np.float64)
            searches.append(functional.pgpe(
                center_init=torch.from_numpy(center), center_learning_rate=cfg.center_lr,
                stdev_learning_rate=cfg.stdev_lr, objective_sense="max", ranking_method="centered",
                optimizer="clipup", optimizer_config={"max_speed": cfg.max_speed},
                stdev_init=cfg.stdev_init, stdev_max_change=cfg.stdev_max_change, symmetric=True))
            masks.append(bound > 0)
            rng_state.append(pack_rng(rng))
        n_params = self.dims.n_params
        return ESState(morphology_ids=read_only(ids.copy()), seed=int(seed), generation=0,
                       searches=tuple(searches),
                       mask=read_only(np.array(masks, bool).reshape(len(ids), n_params)),
                       best_weights=read_only(np.zeros((len(ids), n_params))),
                       best_fitness=read_only(np.full(len(ids), -np.inf)),
                       rng_state=read_only(np.array(rng_state, np.uint64).reshape(len(ids), 6)))

    def _ask(self, state: ESState) -> tuple[Candidates, ESState]:
        """Per body: pop_size symmetric samples (+e1, -e1, +e2, ...), then the centre (g >= 1)."""
        cfg, n_params = self.config, self.dims.n_params
        n_pairs = cfg.pop_size // 2
        with_center = state.generation > 0
        weights = np.empty((state.n_morphologies, cfg.pop_size + with_center, n_params))
        eps = np.empty((n_pairs, n_params))
        rng_state = np.empty_like(state.rng_state)
        for m, search in enumerate(state.searches):
            rng = unpack_rng(state.rng_state[m])
            rng.standard_normal(out=eps)
            eps *= state.mask[m]
            center = search.optimizer_state.center.numpy()
            step = eps * search.stdev.numpy()
            weights[m, 0:cfg.pop_size:2] = center + step
            weights[m, 1:cfg.pop_size:2] = center - step
            if with_center:
                weights[m, -1] = center
            rng_state[m] = pack_rng(rng)
        return (Candidates.for_bodies(state.morphology_ids, weights),
                dataclasses.replace(state, rng_state=read_only(rng_state)))

    def _tell(self, state: ESState, fitness: np.ndarray) -> tuple[ESState, dict[str, np.ndarray]]:
        """Updates every search from its samples' fitness (NaN ranks as -inf) and the best so far.

        Returns:
            (state, metrics) with ``best_fitness`` (M,) (best evaluated so far) and
            ``mean_fitness`` (M,) (of this generation's samples).
        """
        torch, functional = _torch()
        cfg, pending = self.config, state.pending.weights
        scored = np.where(np.isnan(fitness), -np.inf, fitness)
        searches = []
        for m, search in enumerate(state.searches):
            values = torch.from_numpy(pending[m, :cfg.pop_size].copy())
            samples = torch.from_numpy(scored[m, :cfg.pop_size].copy())
            searches.append(functional.pgpe_tell(search, values, samples))
        best_new = np.argmax(scored, axis=1)
        new_fitness = scored[np.arange(len(scored)), best_new]
        improved = new_fitness > state.best_fitness
        best_weights = np.where(improved[:, None], pending[np.arange(len(scored)), best_new],
                                state.best_weights)
        best_fitness = np.where(improved, new_fitness, state.best_fitness)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(fitness[:, :cfg.pop_size], axis=1)
        new_state = dataclasses.replace(state, searches=tuple(searches),
                                        best_weights=read_only(best_weights),
                                        best_fitness=read_only(best_fitness))
        metrics = {"best_fitness": best_fitness.copy(), "mean_fitness": mean}
        return new_state, metrics

    @staticmethod
    def best(state: ESState) -> tuple[np.ndarray, np.ndarray]:
        """(fitness (M,), weights (M, W)) of the best evaluated controller of each body."""
        return state.best_fitness.copy(), state.best_weights.copy()
