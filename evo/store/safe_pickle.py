"""Reading pickled data files without running code from them.

The paper publishes its landscape as pickles (``raw_results.npy``: an ``np.save`` of a dict;
``updated_results.pkl``). Unpickling calls whatever a file names, so a crafted file could run
any command. ``load`` admits only the data types those files consist of — containers, numbers,
strings, NumPy arrays, dtypes and scalars — and refuses anything else, naming it, before it is
called (the restricted-``Unpickler.find_class`` pattern of Python's ``pickle`` documentation).
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np
from numpy.lib import format as npy_format

_ALLOWED = {
    "builtins": {"dict", "list", "tuple", "set", "frozenset", "int", "float", "complex", "str",
                 "bytes", "bytearray", "bool", "slice"},
    "collections": {"OrderedDict"},
    "_codecs": {"encode"},  # how protocol-2 pickles spell bytes
    "copyreg": {"_reconstructor"},
    "numpy": {"ndarray", "dtype"},
    "numpy.core.multiarray": {"_reconstruct", "scalar"},
    "numpy._core.multiarray": {"_reconstruct", "scalar"},
    "numpy.core.numeric": {"_frombuffer"},  # protocol-5 arrays
    "numpy._core.numeric": {"_frombuffer"},
}
_NUMPY_DTYPE_MODULES = ("numpy.dtypes",)  # numpy 2 pickles dtypes as numpy.dtypes.Float64DType


class UnsafePickleError(ValueError):
    """A pickle names something other than plain data; it was not loaded."""


class _DataUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if name in _ALLOWED.get(module, ()) or (module in _NUMPY_DTYPE_MODULES
                                                 and name.endswith("DType")):
            return super().find_class(module, name)
        raise UnsafePickleError(f"refusing to load {module}.{name}: only plain data (containers, "
                                "numbers, strings, NumPy arrays) may appear in this file")


def loads(data: bytes):
    """Unpickles ``data`` if it holds only plain data.

    Raises:
        UnsafePickleError: naming the first class or function the pickle references that is
            not plain data (nothing it names has been called).
    """
    return _DataUnpickler(io.BytesIO(data)).load()


def load(path):
    """Loads a pickle file or an ``.npy`` file (object arrays included) holding only plain data.

    An ``.npy`` file of a plain dtype is read by NumPy without pickling; one of dtype object
    (what ``np.save`` of a dict writes) has its pickled payload read by the restricted
    unpickler. A 0-d object array is returned as its item.

    Raises:
        UnsafePickleError: as ``loads``.
        FileNotFoundError, and the unpickler's or NumPy's errors on malformed files.
    """
    path = Path(path)
    with open(path, "rb") as f:
        if f.read(6) != b"\x93NUMPY":
            f.seek(0)
            return _DataUnpickler(f).load()
        f.seek(0)
        version = npy_format.read_magic(f)
        read_header = {(1, 0): npy_format.read_array_header_1_0,
                       (2, 0): npy_format.read_array_header_2_0}.get(version)
        if read_header is None:
            raise UnsafePickleError(f"{path}: unsupported .npy format version {version}")
        shape, _, dtype = read_header(f)
        if not dtype.hasobject:
            f.seek(0)
            return np.load(f, allow_pickle=False)
        array = _DataUnpickler(f).load()
    if not isinstance(array, np.ndarray) or array.shape != tuple(shape):
        raise UnsafePickleError(f"{path}: the pickled payload is not the array its header announces")
    return array.item() if array.shape == () else array
