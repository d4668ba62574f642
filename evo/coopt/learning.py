"""Lifetime learning inside co-optimization: a new individual's controller is trained on its own
body for a few inner generations before selection judges it.

The paper explains co-optimization's failure by new bodies being judged with controllers never
adapted to them; learning is the remedy the field proposes. ``Learning`` says which method
trains (``es``: PGPE, ``evo.trainers.es``, the sweep's ``--trainer pgpe``; ``afpo``: the paper's
controller trainer, ``evo.trainers.afpo``, its initial population mutants of the controller;
``grad``: Adam through the differentiable simulator, ``evo.trainers.gradient``), for how many
inner generations or steps K, which individuals learn (by how they were made: body mutants and random
newcomers by default) and what is inherited:

* ``lamarckian``: the learned controller replaces the genome's, and its fitness counts;
* ``baldwinian``: only the learned fitness counts; the genome keeps the unlearned controller.

``learn`` trains every learner of a generation, across all runs, as one batch, so each inner
generation (or gradient step) is one batched simulation, like the outer loop's. A learner's
search starts at its controller; an ES search draws from its own stream ``keyed_rng(seed, run,
uid)``, so its result depends on nothing else in the batch. Its fitness after learning is the
best of its own evaluation and every controller the search evaluated (learning never lowers
it), as the landscape's values are the best a trainer found; the gradient's best controller is
evaluated once more by the evaluator, so that every fitness selection sees comes from the same
forward simulation. Episodes are the currency: a learner costs ``episodes_per_learner`` beyond
its own evaluation (a gradient step's episode also runs backwards, at about three times the
CPU time of a forward one, and runs in the driver's process, not on Ray workers).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Callable

import numpy as np

from evo.population import MUTATIONS
from evo.trainers import LEARNING_METHODS, TrainerSpec
from evo.trainers.afpo import AFPOConfig
from evo.trainers.es import ESConfig

if TYPE_CHECKING:
    from evo.trainers.gradient import GradConfig

METHODS = tuple(LEARNING_METHODS)
INHERITANCE = ("lamarckian", "baldwinian")
LEARN_ON = ("body", "brain", "random")
DEFAULT_LEARN_ON = ("body", "random")
DEFAULT_POP = 10


class LearningConfigError(ValueError):
    """A --learning, --inheritance, --learn-on or --learning-pop value that cannot be used."""


@dataclasses.dataclass(frozen=True)
class Learning:
    """What lifetime learning does.

    Attributes:
        method: a name in ``METHODS``.
        steps: K, inner generations (the first evaluates ``pop_size`` samples around the
            controller, each later one ``pop_size`` samples and the search's centre).
        inheritance: ``lamarckian`` or ``baldwinian``.
        learn_on: who learns, by mutation: ``body`` and ``brain`` mutants, ``random``
            newcomers (the initial population's individuals included).
        pop_size: the ES search's samples per generation (even), or AFPO's population
            (unused by ``grad``).
        lr: the gradient's Adam learning rate (unused by ``es``).
    """

    method: str
    steps: int
    inheritance: str = "lamarckian"
    learn_on: tuple[str, ...] = DEFAULT_LEARN_ON
    pop_size: int = DEFAULT_POP
    lr: float = 0.01

    def __post_init__(self):
        if self.method not in METHODS:
            raise LearningConfigError(f"--learning method must be one of {', '.join(METHODS)}, "
                                      f"got {self.method!r}")
        if not isinstance(self.steps, (int, np.integer)) or self.steps < 1:
            raise LearningConfigError(f"--learning {self.method}:K needs K >= 1 inner "
                                      f"generations, got {self.steps!r}")
        if self.inheritance not in INHERITANCE:
            raise LearningConfigError(f"--inheritance must be one of {', '.join(INHERITANCE)}, "
                                      f"got {self.inheritance!r}")
        learn_on = tuple(sorted(set(self.learn_on), key=LEARN_ON.index)) if all(
            m in LEARN_ON for m in self.learn_on) else None
        if not learn_on:
            raise LearningConfigError(f"--learn-on takes one or more of {', '.join(LEARN_ON)}, "
                                      f"got {','.join(self.learn_on) or 'nothing'}")
        object.__setattr__(self, "learn_on", learn_on)
        if self.pop_size < 2 or (self.spec.even_pop and self.pop_size % 2):
            raise LearningConfigError(f"--learning-pop must be >= 2 (and even for es), got {self.pop_size}")
        if not self.lr > 0:
            raise LearningConfigError(f"--learning-lr must be > 0, got {self.lr}")

    @classmethod
    def parse(cls, text: str, **options) -> "Learning":
        """``METHOD:K`` (e.g. ``es:5``) with the other fields as keywords."""
        method, _, steps = str(text).partition(":")
        try:
            k = int(steps)
        except ValueError:
            raise LearningConfigError(f"--learning takes METHOD:K (e.g. es:5), got {text!r}") from None
        return cls(method.strip(), k, **options)

    @property
    def spec(self) -> TrainerSpec:
        """The trainer that learns."""
        return LEARNING_METHODS[self.method]

    @property
    def trainer(self) -> ESConfig | AFPOConfig:
        """The ES or AFPO trainer's settings (their defaults but population and length)."""
        return self.spec.configure(self.pop_size, self.steps)

    def gradient(self, precision: str) -> "GradConfig":
        """The gradient's settings (``GradConfig``'s defaults, the paper's 500-step episode,
        but K Adam steps and the learning rate)."""
        from evo.trainers.gradient import GradConfig

        return GradConfig(iterations=self.steps, lr=self.lr, precision=precision)

    @property
    def episodes_per_learner(self) -> int:
        """Episodes one learner's training costs beyond its own evaluation: ES, its samples
        and centres; AFPO, its populations; the gradient, K training episodes and one
        evaluation of the best."""
        if self.spec.gradient:
            return self.steps + 1
        return self.trainer.episodes_per_morphology

    def learns(self, mutation: np.ndarray) -> np.ndarray:
        """bool (n,): which individuals, by mutation code (``MUTATIONS``), learn."""
        names = set(self.learn_on) | ({"initial"} if "random" in self.learn_on else set())
        codes = [MUTATIONS.index(m) for m in names]
        return np.isin(np.asarray(mutation), codes)

    def episodes(self, mutation: np.ndarray) -> np.ndarray:
        """int64 (n,): what each new individual costs, by mutation code: its own evaluation,
        plus ``episodes_per_learner`` if it learns."""
        return 1 + self.learns(mutation) * np.int64(self.episodes_per_learner)

    def to_dict(self) -> dict:
        """The manifest's ``learning`` entry."""
        settings = {"lr": float(self.lr)} if self.spec.gradient else {"pop_size": int(self.pop_size)}
        return {"method": self.method, "steps": int(self.steps), "inheritance": self.inheritance,
                "learn_on": list(self.learn_on), **settings}


@dataclasses.dataclass(frozen=True)
class Learned:
    """What learning gave a generation's learners (n of them, in the order given); each cost
    ``Learning.episodes_per_learner`` episodes.

    Attributes:
        fitness: float64 (n,), after learning: the best of the learner's own evaluation and
            its search's (NaN only if every one failed).
        weights: float64 (n, W), the controller of that fitness.
        env_steps: int64, the env steps simulated outside ``evaluate`` (the gradient's training
            episodes; 0 for ES and AFPO, whose every episode goes through it).
    """

    fitness: np.ndarray
    weights: np.ndarray
    env_steps: int


Evaluate = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def learn(learning: Learning, grid: str, seed: int, keys: np.ndarray, body_ids: np.ndarray,
          weights: np.ndarray, fitness: np.ndarray, evaluate: Evaluate,
          precision: str = "f64", task: str | None = None) -> Learned:
    """Trains every learner's controller on its body for ``learning.steps`` inner generations
    (ES) or Adam steps (grad).

    Args:
        learning: the settings.
        grid: the body grid.
        seed: the invocation's seed.
        keys: int (n, 2), each learner's (run, uid): its stream is keyed_rng(seed, run, uid).
        body_ids: int64 (n,) the learners' bodies.
        weights: float64 (n, W) their controllers, where the searches start.
        fitness: float64 (n,) their own evaluation (the search's unevaluated first centre).
        evaluate: (body_ids (N,), weights (N, W)) -> (fitness (N,), env_steps (N,)); row i
            answers row i alone.
        precision: the gradient's simulator precision.
        task: the task's name (sizes the searches' controllers; ``evaluate`` runs it).

    Returns:
        The Learned results.
    """
    n = len(body_ids)
    if n == 0:
        return Learned(np.zeros(0), np.zeros((0, weights.shape[1])), 0)
    if learning.spec.gradient:
        return _learn_by_gradient(learning, grid, seed, body_ids, weights, fitness, evaluate,
                                  precision, task)
    trainer = learning.trainer.make(grid, task)
    state = trainer.init(body_ids, seed, centers=weights, keys=np.asarray(keys, np.int64))
    while not trainer.done(state):
        candidates, state = trainer.ask(state)
        f, _ = evaluate(candidates.body_id.reshape(-1),
                        candidates.weights.reshape(-1, candidates.weights.shape[-1]))
        state, _ = trainer.tell(state, candidates, np.asarray(f).reshape(candidates.shape))
    searched, searched_weights = trainer.best(state)
    return _better_of(fitness, weights, searched, searched_weights, 0)


def _learn_by_gradient(learning: Learning, grid: str, seed: int, body_ids, weights, fitness,
                       evaluate: Evaluate, precision: str, task: str | None = None) -> Learned:
    """K Adam steps through the differentiable simulator from each learner's controller
    (``evo.trainers.gradient.train_gradient``), then the best one evaluated by ``evaluate``."""
    from evo.trainers.gradient import train_gradient
    from voxtaichi.morphology import bodies_from_ids

    result = train_gradient(bodies_from_ids(body_ids, grid), body_ids, seed=seed,
                            config=learning.gradient(precision), init_params=weights, task=task)
    evaluated, _ = evaluate(body_ids, result.best_params)
    return _better_of(fitness, weights, np.asarray(evaluated, np.float64), result.best_params,
                      int(result.env_steps.sum()))


def _better_of(fitness, weights, searched, searched_weights, env_steps: int) -> Learned:
    """Each learner's own controller or the training's, whichever has the higher fitness (NaN
    ranks lowest)."""
    own = np.where(np.isnan(fitness), -np.inf, fitness)
    better = np.where(np.isnan(searched), -np.inf, searched) > own
    out_fitness = np.where(better, searched, fitness)
    out_weights = np.where(better[:, None], searched_weights, weights)
    return Learned(out_fitness, out_weights, env_steps)
