"""What every analysis returns: its numbers (written as JSON), its figures and a sentence."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Result:
    """One analysis' output.

    Attributes:
        name: the analysis (its CLI name), also the stem of its JSON file.
        numbers: JSON-ready numbers (NaN and inf are written as null).
        figures: PNG paths written.
        summary: one sentence saying what the figures show, with the key numbers.
    """

    name: str
    numbers: dict
    figures: list[Path] = field(default_factory=list)
    summary: str = ""

    def write_json(self, out_dir) -> Path:
        path = Path(out_dir) / f"{self.name}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(jsonable(self.numbers), indent=1, allow_nan=False) + "\n")
        return path


def jsonable(value):
    """NumPy scalars and arrays to Python, NaN/inf to None, recursively."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, Path):
        return str(value)
    return value
