"""Morphology id lists (``--ids``): a text file of integers or a 1-D integer ``.npy``, checked.

Every id must be a viable body of the grid; a file that is not such a list is refused with one
line naming it (``IdListError``), never read in part.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from evo import store
from voxtaichi.morphology import (InvalidBodyError, bodies_from_ids, grid_shape, is_viable,
                                  viability_rule)
from voxtaichi.npy import load_array

HINT = ("give a text file of morphology ids (non-negative integers separated by spaces, commas "
        "or newlines; # starts a comment) or a 1-D integer .npy array")


class IdListError(store.RecordFileError):
    """An id-list file is unreadable, empty, or holds something other than viable ids."""


def check_viable(ids: np.ndarray, grid: str) -> None:
    """Raises InvalidBodyError naming the ids that are not viable on ``grid`` (ValueError for
    ids outside it)."""
    viable = is_viable(bodies_from_ids(ids, grid)) if len(ids) else np.ones(0, bool)
    if not viable.all():
        raise InvalidBodyError(f"ids not viable on grid {grid} (need {viability_rule(grid_shape(grid))}): "
                               f"{np.asarray(ids)[~viable][:10].tolist()}")


def _parse_text(path: Path) -> np.ndarray:
    text = path.read_bytes().decode("utf-8")
    tokens = [t for line in text.splitlines() for t in re.split(r"[\s,]+", line.split("#")[0])
              if t]
    bad = next((t for t in tokens if not re.fullmatch(r"[0-9]{1,20}", t)), None)
    if bad is not None:
        raise ValueError(f"{bad[:20]!r} is not a non-negative integer")
    values = [int(t) for t in tokens]
    if any(v >= 2 ** 63 for v in values):
        raise ValueError("an id beyond int64")
    return np.array(values, np.int64)


def read_ids(path, grid: str) -> tuple[int, ...]:
    """The ids of an id-list file, in file order.

    Raises:
        IdListError: naming the file: unreadable, empty, not integers, not 1-D, or ids that
            are not viable bodies of ``grid``.
    """
    path = Path(path)
    try:
        if path.suffix.lower() == ".npy":
            ids = load_array(path)
            if ids.dtype.kind not in "iu" or ids.ndim != 1:
                raise ValueError(f"a {ids.dtype} array of shape {ids.shape}, not 1-D integers")
        else:
            ids = _parse_text(path)
    except FileNotFoundError:
        raise IdListError(f"{path}: no such id-list file") from None
    except (OSError, ValueError) as e:  # UnicodeDecodeError is a ValueError
        raise IdListError(f"{path}: not an id list ({store.short(e)}); {HINT}") from None
    if not len(ids):
        raise IdListError(f"{path}: holds no ids; {HINT}")
    try:
        check_viable(ids, grid)
    except ValueError as e:
        raise IdListError(f"{path}: {e}; list only viable {grid} bodies") from None
    return tuple(int(i) for i in ids)
