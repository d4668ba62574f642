"""Lifetime learning inside co-optimization: a new individual's controller is trained on its own
body for a few inner generations before selection judges it.

The paper explains co-optimization's failure by new bodies being judged with controllers never
adapted to them; learning is the remedy the field proposes. ``Learning`` says which method
trains (``es``: PGPE, ``evo.trainers.es``, the sweep's ``--trainer pgpe``), for how many inner
generations K, which individuals learn (by how they were made: body mutants and random
newcomers by default) and what is inherited:

* ``lamarckian``: the learned controller replaces the genome's, and its fitness counts;
* ``baldwinian``: only the learned fitness counts; the genome keeps the unlearned controller.

``learn`` trains every learner of a generation, across all runs, as one set of searches, so
each inner generation is one batched evaluation, like the outer loop's. A learner's search
starts at its controller and draws from its own stream ``keyed_rng(seed, run, uid)``, so its
result depends on nothing else in the batch. Its fitness after learning is the best of its
own evaluation and every controller the search evaluated (learning never lowers it), as the
landscape's values are the best a trainer found. Episodes are the currency: a learner costs
``episodes_per_learner`` beyond its own evaluation.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from evo.population import MUTATIONS
from evo.trainers.es import ESConfig

METHODS = ("es",)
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
        pop_size: the inner search's samples per generation (even).
    """

    method: str
    steps: int
    inheritance: str = "lamarckian"
    learn_on: tuple[str, ...] = DEFAULT_LEARN_ON
    pop_size: int = DEFAULT_POP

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
        if self.pop_size < 2 or self.pop_size % 2:
            raise LearningConfigError(f"--learning-pop must be even and >= 2, got {self.pop_size}")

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
    def trainer(self) -> ESConfig:
        """The inner search's settings (``ESConfig``'s defaults but population and length)."""
        return ESConfig(pop_size=self.pop_size, generations=self.steps)

    @property
    def episodes_per_learner(self) -> int:
        """Episodes one learner's search costs beyond its own evaluation."""
        return self.trainer.episodes_per_morphology

    def learns(self, mutation: np.ndarray) -> np.ndarray:
        """bool (n,): which individuals, by mutation code (``MUTATIONS``), learn."""
        names = set(self.learn_on) | ({"initial"} if "random" in self.learn_on else set())
        codes = [MUTATIONS.index(m) for m in names]
        return np.isin(np.asarray(mutation), codes)

    def to_dict(self) -> dict:
        """The manifest's ``learning`` entry."""
        return {"method": self.method, "steps": int(self.steps), "inheritance": self.inheritance,
                "learn_on": list(self.learn_on), "pop_size": int(self.pop_size)}


@dataclasses.dataclass(frozen=True)
class Learned:
    """What learning gave a generation's learners (n of them, in the order given).

    Attributes:
        fitness: float64 (n,), after learning: the best of the learner's own evaluation and
            its search's (NaN only if every one failed).
        weights: float64 (n, W), the controller of that fitness.
        episodes: int64 (n,), the search's episodes (the learner's own evaluation not included).
        env_steps: int64, the env steps they simulated.
    """

    fitness: np.ndarray
    weights: np.ndarray
    episodes: np.ndarray
    env_steps: int


Evaluate = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def learn(learning: Learning, grid: str, seed: int, keys: np.ndarray, body_ids: np.ndarray,
          weights: np.ndarray, fitness: np.ndarray, evaluate: Evaluate) -> Learned:
    """Trains every learner's controller on its body for ``learning.steps`` inner generations.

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

    Returns:
        The Learned results.
    """
    n = len(body_ids)
    if n == 0:
        return Learned(np.zeros(0), np.zeros((0, weights.shape[1])), np.zeros(0, np.int64), 0)
    trainer = learning.trainer.make(grid)
    state = trainer.init(body_ids, seed, centers=weights, keys=np.asarray(keys, np.int64))
    env_steps = 0
    while not trainer.done(state):
        candidates, state = trainer.ask(state)
        shape = candidates.shape
        f, steps = evaluate(candidates.body_id.reshape(-1),
                            candidates.weights.reshape(-1, candidates.weights.shape[-1]))
        env_steps += int(np.asarray(steps).sum())
        state, _ = trainer.tell(state, candidates, np.asarray(f).reshape(shape))
    searched, searched_weights = trainer.best(state)
    own = np.where(np.isnan(fitness), -np.inf, fitness)
    better = searched > own
    out_fitness = np.where(better, searched, fitness)
    out_weights = np.where(better[:, None], searched_weights, weights)
    episodes = np.full(n, learning.episodes_per_learner, np.int64)
    return Learned(out_fitness, out_weights, episodes, env_steps)
