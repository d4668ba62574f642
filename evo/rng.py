"""Random streams that live in frozen optimizer state: PCG64 keyed by integers, packed as 6 uint64.

A stream is ``PCG64(SeedSequence([seed, *keys]))``, so it depends only on the seed and its
keys (a morphology id, a run index), never on which other streams share a batch. Packing the
generator's state into a uint64 row lets a state hold it as a plain read-only array and a
checkpoint store it without pickles.
"""

from __future__ import annotations

import numpy as np

_U64 = (1 << 64) - 1
PACKED_LEN = 6


def keyed_rng(seed: int, *keys: int) -> np.random.Generator:
    """The stream PCG64(SeedSequence([seed, *keys]))."""
    entropy = [int(seed), *(int(k) for k in keys)]
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy)))


def pack_rng(rng: np.random.Generator) -> np.ndarray:
    """The full state of a PCG64 generator as uint64 (6,): state and increment halves, buffer."""
    s = rng.bit_generator.state
    if s["bit_generator"] != "PCG64":
        raise TypeError(f"only PCG64 generators are packed, got {s['bit_generator']}")
    st, inc = s["state"]["state"], s["state"]["inc"]
    return np.array([st >> 64, st & _U64, inc >> 64, inc & _U64, s["has_uint32"], s["uinteger"]],
                    np.uint64)


def unpack_rng(packed: np.ndarray) -> np.random.Generator:
    """A new generator in the state ``pack_rng`` saved (the input is not modified)."""
    hi, lo, inc_hi, inc_lo, has_uint32, uinteger = (int(v) for v in np.asarray(packed))
    bit_generator = np.random.PCG64(0)
    bit_generator.state = {"bit_generator": "PCG64",
                           "state": {"state": hi << 64 | lo, "inc": inc_hi << 64 | inc_lo},
                           "has_uint32": has_uint32, "uinteger": uinteger}
    return np.random.Generator(bit_generator)
