"""Round-off perturbations of an episode's inputs (controller weights, open-loop actions).

A closed-loop or contact-rich episode is chaotic at round-off: inputs that move by one part in
1e12 can end the episode elsewhere. A value that survives such perturbations says something of
the body; one that does not is a lucky draw. The robustness analysis and the gait screen both
measure it this way.
"""

from __future__ import annotations

import hashlib

import numpy as np

RELATIVE = 1e-12
COUNT = 16


def perturbed(values, n: int = COUNT, scale: float = RELATIVE, seed: int = 0) -> np.ndarray:
    """float64 (n, *values.shape): ``values * (1 + scale * N(0, 1))``, n draws (zeros stay zero).

    The noise comes from a stream keyed by the seed and the values' own bits, so an input's
    perturbations do not depend on which other inputs are perturbed beside it.
    """
    values = np.asarray(values, np.float64)
    key = int.from_bytes(hashlib.sha256(values.tobytes()).digest()[:8], "little")
    noise = np.random.default_rng([seed, key]).standard_normal((n, *values.shape))
    return values * (1.0 + scale * noise)
