"""The base every trainer and co-optimizer in ``evo`` extends: evosax's ask/tell over frozen state.

An optimizer object holds static configuration only; everything that changes lives in a
frozen state (NumPy arrays plus packed random-generator state), so a checkpoint is the saved
state. The call shape, with pyribs' ordering contract::

    state = opt.init(...)                            # e.g. a run index or morphology ids
    while not opt.done(state):
        candidates, state = opt.ask(state)           # pure: the input state is unchanged
        results = evaluate(candidates)               # results[i] answers candidate i
        state, metrics = opt.tell(state, candidates, results)

``Optimizer.ask`` and ``Optimizer.tell`` enforce that contract once for every optimizer;
subclasses implement ``init``, ``_ask`` and ``_tell`` (and ``done`` when their budget is not
``config.generations``), as evosax's algorithms implement ``_init/_ask/_tell``. Implementations:
``evo.trainers.afpo.AFPO`` and ``evo.trainers.es.PGPE`` (the landscape's controller trainers) and the
co-optimizers of ``evo.coopt.algorithms``.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any, TypeVar

import numpy as np

from evo.population import Population, read_only

S = TypeVar("S", bound="OptimizerState")


class AskTellError(ValueError):
    """The ask/tell protocol was broken: an ask on an unanswered or finished state, or a tell
    of candidates other than the latest ask's, or of results of the wrong shape."""


@dataclasses.dataclass(frozen=True, eq=False)
class Candidates:
    """One ask's candidates: candidate ``i`` (an index into ``shape``) is body ``body_id[i]``
    driven by controller ``weights[i]``; the tell answers them with results of shape ``shape``.

    Built by ``for_bodies`` (controller trainers) or ``of`` (co-optimizers); ``Optimizer.ask``
    stamps ``generation`` and ``ask_id``.

    Attributes:
        body_id: int64 (*shape), read-only morphology ids.
        weights: float64 (*shape, W), read-only controllers (W = 0: bodies evolve alone).
        individuals: the co-optimizers' candidates with their lineage (uid, parent, age,
            mutation, cell), ``body_id`` and ``weights`` being its own; None for trainers.
        generation: the generation asked (0: the initial population).
        ask_id: the asking state's number of asks, the id a tell must carry.
    """

    body_id: np.ndarray
    weights: np.ndarray
    individuals: Population | None = None
    generation: int = 0
    ask_id: int = 0

    @classmethod
    def for_bodies(cls, morphology_ids: np.ndarray, weights: np.ndarray) -> "Candidates":
        """Controllers for fixed bodies: weights float64 (M, K, W), row [m, k] run on body m."""
        ids = np.broadcast_to(np.asarray(morphology_ids)[:, None], weights.shape[:2])
        return cls(body_id=ids, weights=read_only(weights))

    @classmethod
    def of(cls, individuals: Population) -> "Candidates":
        """The individuals (n,) themselves."""
        return cls(body_id=individuals.body_id, weights=individuals.weights,
                   individuals=individuals)

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the results a tell must give: one per candidate."""
        return self.body_id.shape

    def __len__(self) -> int:
        return self.shape[0]

    def same(self, other: "Candidates") -> bool:
        """Whether ``other`` is these candidates (itself, or equal ids and arrays)."""
        return other is self or (
            isinstance(other, Candidates) and other.ask_id == self.ask_id
            and other.generation == self.generation
            and np.array_equal(other.body_id, self.body_id)
            and np.array_equal(other.weights, self.weights))


_SAVED = (int, np.integer, np.ndarray, Population)


class OptimizerState:
    """Base of the optimizers' frozen dataclass states, and their one checkpoint format.

    A state has the fields ``generation`` (the next to ask), ``ask_id`` (asks so far) and
    ``pending`` (the latest ask's ``Candidates`` until told, else None), which
    ``Optimizer`` reads and writes. It is saved field by field, in field order: ints as
    int64, arrays as they are, a ``Population`` as ``name.<field>`` arrays; ``pending`` never,
    and other values (e.g. PGPE's searches) only by a subclass overriding ``to_arrays`` and
    ``restored``.
    """

    def _saved_fields(self):
        return [(f.name, getattr(self, f.name)) for f in dataclasses.fields(self)
                if f.name != "pending" and isinstance(getattr(self, f.name), _SAVED)]

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The state as named arrays (``evo.store.save_arrays``), so a run can stop and go on.

        Raises:
            AskTellError: while an ask awaits its tell (save between a tell and the next ask).
        """
        if self.pending is not None:
            raise AskTellError("a state awaiting tell() cannot be saved")
        out = {}
        for name, value in self._saved_fields():
            if isinstance(value, Population):
                out.update({f"{name}.{k}": v for k, v in value.arrays().items()})
            else:
                out[name] = value if isinstance(value, np.ndarray) else np.int64(value)
        return out

    def restored(self: S, arrays) -> S:
        """This state, as a template (a fresh ``init`` of the same run gives the dtypes, the
        leading lengths and what is not saved), with every saved field read from ``arrays``.

        Raises:
            ValueError: if a field is missing, or an array has another rank or leading length.
        """
        fields: dict[str, Any] = {}
        for name, value in self._saved_fields():
            if isinstance(value, Population):
                prefix = f"{name}."
                part = {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}
                try:
                    fields[name] = Population.from_arrays(part)
                except KeyError as e:
                    raise ValueError(f"the saved state lacks {prefix}{e.args[0]}") from None
            elif name not in arrays:
                raise ValueError(f"the saved state lacks {name!r}")
            elif not isinstance(value, np.ndarray):
                fields[name] = int(arrays[name])
            else:
                saved = np.asarray(arrays[name])
                if saved.ndim != value.ndim or saved.shape[:1] != value.shape[:1]:
                    raise ValueError(f"the saved {name!r} has shape {saved.shape}, not "
                                     f"{value.shape[:1]} + ...")
                fields[name] = read_only(saved.astype(value.dtype, copy=True))
        return dataclasses.replace(self, **fields)


class Optimizer(abc.ABC):
    """init / ask / tell / done over explicit frozen state; holds configuration only.

    ``ask`` and ``tell`` check the protocol and keep ``generation``, ``ask_id`` and
    ``pending``; subclasses implement ``init``, ``_ask`` and ``_tell``. ``done`` is the
    generation budget ``config.generations`` unless overridden.
    """

    config: Any

    @abc.abstractmethod
    def init(self, *args: Any, **kwargs: Any) -> OptimizerState:
        """A fresh state, before the initial population is asked."""

    def done(self, state: OptimizerState) -> bool:
        """Whether all ``generations`` generations (the initial one included) have been told."""
        return state.generation >= self.config.generations

    def ask(self, state: S) -> tuple[Candidates, S]:
        """The next candidates; a pure function of ``state`` (asking it again gives the same).

        Returns:
            (candidates, state): the state expects a ``tell`` of exactly these candidates,
            with results in their order.

        Raises:
            AskTellError: if the state's last ask is unanswered, or the run is done.
        """
        if state.pending is not None:
            raise AskTellError("ask() on a state whose last ask() has not been told")
        if self.done(state):
            raise AskTellError(f"ask() on a finished run: it is done "
                               f"({state.generation} generations told)")
        proposal, state = self._ask(state)
        candidates = dataclasses.replace(proposal, generation=state.generation,
                                         ask_id=state.ask_id + 1)
        return candidates, dataclasses.replace(state, ask_id=candidates.ask_id,
                                               pending=candidates)

    def tell(self, state: S, candidates: Candidates, results) -> tuple[S, dict]:
        """Learns from the evaluated candidates of the latest ask and moves on one generation.

        Args:
            state: the state returned by the ask that produced ``candidates``.
            candidates: that ask's candidates.
            results: float (*candidates.shape); results[i] answers candidate i; NaN = a
                failed evaluation, never preferred.

        Returns:
            (state, metrics): metrics has ``generation`` (the generation told) and the
            optimizer's own entries.

        Raises:
            AskTellError: if ``candidates`` is not the latest ask of ``state`` (none pending,
                stale, or answered already), or ``results`` has another shape.
        """
        pending = self._pending(state, candidates)
        results = np.asarray(results, np.float64)
        if results.shape != pending.shape:
            raise AskTellError(f"tell() got results of shape {results.shape} for candidates of "
                               f"shape {pending.shape}")
        told, metrics = self._tell(state, results)
        return (dataclasses.replace(told, generation=state.generation + 1, pending=None),
                {"generation": state.generation, **metrics})

    def inherit(self, state: S, candidates: Candidates, weights) -> tuple[Candidates, S]:
        """The latest ask's candidates with other controllers, before they are told: Lamarckian
        learning (``evo.coopt.learning``) makes the learned controller the genome's.

        Args:
            state, candidates: as for ``tell``.
            weights: float64 (*candidates.shape, W), the controllers to keep instead.

        Returns:
            (candidates, state): the revised candidates, which the tell must then answer.

        Raises:
            AskTellError: as ``tell``, or if ``weights`` has another shape.
        """
        pending = self._pending(state, candidates)
        weights = np.asarray(weights, np.float64)
        if weights.shape != pending.weights.shape:
            raise AskTellError(f"inherit() got controllers of shape {weights.shape} for "
                               f"candidates' controllers of shape {pending.weights.shape}")
        weights = read_only(weights.copy())
        individuals = (None if pending.individuals is None else
                       pending.individuals.replace(weights=weights))
        revised = dataclasses.replace(pending, weights=weights, individuals=individuals)
        return revised, dataclasses.replace(state, pending=revised)

    @staticmethod
    def _pending(state: OptimizerState, candidates: Candidates) -> Candidates:
        """The state's pending ask, which ``candidates`` must be."""
        pending = state.pending
        if pending is None or not pending.same(candidates):
            expected = "an ask() first" if pending is None else f"ask {pending.ask_id}"
            raise AskTellError(f"tell() must answer the latest ask() of this state: got "
                               f"candidates of ask {getattr(candidates, 'ask_id', None)}, the "
                               f"state expects {expected}")
        return pending

    @abc.abstractmethod
    def _ask(self, state: S) -> tuple[Candidates, S]:
        """(candidates without generation and ask_id, state after drawing them)."""

    @abc.abstractmethod
    def _tell(self, state: S, results: np.ndarray) -> tuple[S, dict]:
        """(state after learning from ``results`` of ``state.pending``, metrics); ``tell``
        then advances the generation and clears ``pending``."""
