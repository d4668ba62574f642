"""The optimizer protocol every trainer and co-optimizer in ``evo`` follows (evosax's call shape).

An optimizer object holds static configuration only; everything that changes lives in a
frozen state (NumPy arrays plus packed random-generator state), so a checkpoint is the saved
state. The call shape, with pyribs' ordering contract::

    state = opt.init(...)                            # e.g. a run index or morphology ids
    while not opt.done(state):
        candidates, state = opt.ask(state)           # pure: the input state is unchanged
        results = evaluate(candidates)               # row i answers candidate i
        state, metrics = opt.tell(state, candidates, results)

``tell`` refuses candidates that are not the latest ``ask`` of that state (``AskTellError``,
a ValueError) and results of the wrong length. Implementations: ``evo.afpo.AFPO`` (the
landscape's controller trainer) and the co-optimizers of ``evo.coopt``.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable


class AskTellError(ValueError):
    """``tell`` got candidates other than the latest ``ask``'s, or results of the wrong shape."""


@runtime_checkable
class Optimizer(Protocol):
    """init / ask / tell / done over explicit frozen state."""

    def init(self, *args: Any, **kwargs: Any) -> Any:
        """A fresh state."""

    def ask(self, state: Any) -> tuple[Any, Any]:
        """(candidates, state): the next candidates to evaluate and the state expecting them."""

    def tell(self, state: Any, candidates: Any, results: Any) -> tuple[Any, dict]:
        """(state, metrics) after selection from the evaluated candidates."""

    def done(self, state: Any) -> bool:
        """Whether the run has used its budget."""


def check_answers(pending_id: int | None, candidates_id: Any, n_expected: int, n_results: int) -> None:
    """Checks that a tell answers the latest ask and has one result per candidate.

    Args:
        pending_id: the ask id the state waits for (None: no ask pending).
        candidates_id: the ask id the candidates carry.
        n_expected: candidates of that ask.
        n_results: results given.

    Raises:
        AskTellError: naming what is wrong.
    """
    if pending_id is None or candidates_id != pending_id:
        expected = "an ask() first" if pending_id is None else f"ask {pending_id}"
        raise AskTellError(f"tell() must answer the latest ask() of this state: got candidates "
                           f"of ask {candidates_id}, the state expects {expected}")
    if n_results != n_expected:
        raise AskTellError(f"tell() got {n_results} results for {n_expected} candidates")
