"""Controller trainers for fixed bodies: the paper's AFPO, PGPE (evotorch) and gradients through the physics.

``TRAINERS`` names each once. A trainer has two recorded names: ``name`` (a landscape sweep's
``--trainer`` and its manifest: "afpo-paper", "pgpe") and ``method`` (lifetime learning's
``--learning METHOD:K`` and a co-optimization manifest's ``learning.method``: "afpo", "es",
"grad"); both stay as the records have them. The sweep and lifetime learning ask the spec, never
the name.
"""

from __future__ import annotations

import dataclasses

from evo.trainers.afpo import AFPOConfig
from evo.trainers.es import ESConfig


@dataclasses.dataclass(frozen=True)
class TrainerSpec:
    """What a trainer name stands for.

    Attributes:
        name: its name in landscape records (None: it does not train landscapes).
        method: its name as a lifetime-learning method.
        config_class: its ask/tell settings (``AFPOConfig``, ``ESConfig``), or None for the
            gradient, which is no ask/tell trainer (``evo.trainers.gradient.train_gradient``).
        sigma_field: the settings' field that a sweep's ``--sigma`` sets.
        takes_newcomers: whether a sweep's ``--newcomers`` applies.
        even_pop: whether its population must be even (PGPE's symmetric pairs).
    """

    name: str | None
    method: str
    config_class: type | None
    sigma_field: str | None = None
    takes_newcomers: bool = False
    even_pop: bool = False

    @property
    def gradient(self) -> bool:
        """Whether it trains through the differentiable simulator (not ask/tell)."""
        return self.config_class is None

    def configure(self, pop_size: int, generations: int, sigma: float | None = None,
                  n_newcomers: int | None = None):
        """Its settings: the given population and length (and a sweep's sigma and newcomers
        where it has them), the rest its defaults."""
        fields = {"pop_size": pop_size, "generations": generations}
        if sigma is not None and self.sigma_field:
            fields[self.sigma_field] = sigma
        if n_newcomers is not None and self.takes_newcomers:
            fields["n_newcomers"] = n_newcomers
        return self.config_class(**fields)


TRAINERS = (
    TrainerSpec("afpo-paper", "afpo", AFPOConfig, sigma_field="sigma", takes_newcomers=True),
    TrainerSpec("pgpe", "es", ESConfig, sigma_field="stdev_init", even_pop=True),
    TrainerSpec(None, "grad", None),
)
"""Every controller trainer."""

SWEEP_TRAINERS = {spec.name: spec for spec in TRAINERS if spec.name is not None}
LEARNING_METHODS = {spec.method: spec for spec in TRAINERS}
