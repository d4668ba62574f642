"""The co-optimizers' population: a struct of arrays over individuals (body id + controller).

Every array leads with the individual axis; a ``Population`` is immutable (its arrays are
read-only copies), so it can sit inside frozen optimizer state and be checkpointed as is.
"""

from __future__ import annotations

import dataclasses

import numpy as np

MUTATIONS = ("initial", "random", "body", "brain")
"""How an individual was made, indexed by ``Population.mutation``: one of the initial
individuals, a random individual injected later, a body mutant, a brain mutant."""
INITIAL, RANDOM, BODY, BRAIN = range(len(MUTATIONS))
NO_PARENT = -1
NO_CELL = -1

_DTYPES = {"uid": np.int64, "parent_uid": np.int64, "body_id": np.int64, "weights": np.float64,
           "age": np.int64, "mutation": np.int8, "fitness": np.float64, "cell": np.int64}


def _frozen(value, dtype) -> np.ndarray:
    """``value`` itself if it already is a read-only array of ``dtype``, else a read-only copy."""
    if isinstance(value, np.ndarray) and value.dtype == dtype and not value.flags.writeable:
        return value
    return read_only(np.array(value, dtype=dtype, copy=True))


def read_only(a: np.ndarray) -> np.ndarray:
    """An array nobody else can write (fresh, or a view of read-only data), made read-only."""
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class Population:
    """Individuals of one run, in order. Arrays given are copied unless already read-only.

    Attributes:
        uid: int64 (n,), unique within a run, assigned in order of creation.
        parent_uid: int64 (n,), the parent's uid; -1 for initial and random individuals.
        body_id: int64 (n,), base-5 morphology id (``voxtaichi.morphology``).
        weights: float64 (n, W), flat controllers (``evo.mlp`` layout); W = 0 when the
            optimizer evolves bodies alone.
        age: int64 (n,), AFPO age (generations of the oldest ancestor line, see the optimizer).
        mutation: int8 (n,), index into ``MUTATIONS``.
        fitness: float64 (n,), NaN before evaluation (and for a failed evaluation).
        cell: int64 (n,), MAP-Elites cell id, -1 when the optimizer has no archive.
    """

    uid: np.ndarray
    parent_uid: np.ndarray
    body_id: np.ndarray
    weights: np.ndarray
    age: np.ndarray
    mutation: np.ndarray
    fitness: np.ndarray
    cell: np.ndarray

    def __post_init__(self):
        n = None
        for name, dtype in _DTYPES.items():
            a = _frozen(getattr(self, name), dtype)
            object.__setattr__(self, name, a)
            n = a.shape[0] if n is None and a.ndim else n
            if a.ndim != (2 if name == "weights" else 1) or a.shape[0] != n:
                raise ValueError(f"Population field {name!r} has shape {a.shape}, expected "
                                 f"({n}{', W' if name == 'weights' else ''})")

    def __len__(self) -> int:
        return len(self.uid)

    @property
    def n_params(self) -> int:
        """Controller length W."""
        return self.weights.shape[1]

    @classmethod
    def empty(cls, n_params: int) -> "Population":
        """A population of no individuals with controllers of length ``n_params``."""
        return cls(**{name: np.zeros((0, n_params) if name == "weights" else 0, dtype)
                      for name, dtype in _DTYPES.items()})

    @classmethod
    def concat(cls, *parts: "Population") -> "Population":
        """The individuals of ``parts``, in order (all with the same controller length)."""
        return cls(**{name: read_only(np.concatenate([getattr(p, name) for p in parts]))
                      for name in _DTYPES})

    def take(self, index) -> "Population":
        """The individuals at ``index`` (int array, bool mask or slice), in that order."""
        # fancy indexing makes fresh arrays, a slice a view of read-only arrays: no copies
        return Population(**{name: read_only(getattr(self, name)[index]) for name in _DTYPES})

    def replace(self, **fields) -> "Population":
        """A copy with some fields replaced."""
        return dataclasses.replace(self, **fields)

    def arrays(self) -> dict[str, np.ndarray]:
        """The fields as a dict of arrays (read-only views)."""
        return {name: getattr(self, name) for name in _DTYPES}

    @classmethod
    def from_arrays(cls, arrays) -> "Population":
        """Inverse of ``arrays``.

        Raises:
            KeyError: if a field is missing.
        """
        return cls(**{name: arrays[name] for name in _DTYPES})
