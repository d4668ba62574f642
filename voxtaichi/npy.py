"""Plain ``.npy`` files read without pickles; every way a malformed file fails is one ValueError.

NumPy parses an ``.npy`` header as a Python literal, so a damaged header raises SyntaxError or
tokenize.TokenError besides the usual OSError/ValueError; readers of user files want one type.
"""

from __future__ import annotations

import tokenize

import numpy as np

READ_ERRORS = (OSError, ValueError, EOFError, SyntaxError, tokenize.TokenError)
"""What ``np.load`` raises on a malformed file (the header is parsed as a Python literal)."""


def load_array(path) -> np.ndarray:
    """The array of an ``.npy`` file (object arrays refused: they are pickles).

    Raises:
        FileNotFoundError: no such file (OSError: unreadable).
        ValueError: the file is not one plain ``.npy`` array; the message says why (one line).
    """
    with open(path, "rb") as f:
        magic = f.read(6)
    if magic[:2] == b"PK":
        raise ValueError("an .npz archive of several arrays, not one .npy array")
    if magic != b"\x93NUMPY":  # np.load would take anything else for a pickle
        raise ValueError("not an .npy file (no NumPy header)")
    try:
        array = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise
    except READ_ERRORS as e:
        text = " ".join(str(e).split())[:120]
        raise ValueError(f"not a readable .npy array ({type(e).__name__}: {text})") from None
    return array
