"""Array operations every task shares: one code path for NumPy arrays and torch tensors, and
what EvoGym's Python API reports (positions, centre of mass).

Task code takes its array namespace from the arrays given (`namespace`), so the same reward and
observation run in the NumPy evaluators and, differentiably, on torch tensors
(`voxtaichi.autograd`). Values follow EvoGym's Python API exactly: positions are reported as
(x / 0.1) * 0.1 and means are plain left-to-right sums divided by n.
"""

from __future__ import annotations

import numpy as np

from voxtaichi.physics.constants import VOXEL_SIZE


class _NumpyOps:
    """The few array operations tasks need, for NumPy arrays."""

    @staticmethod
    def asarray(values, like):
        """NumPy bookkeeping (bool or int arrays) as an array of `like`'s kind."""
        return np.asarray(values)

    @staticmethod
    def counts(n_points, like):
        """Point counts as divisors: NumPy keeps the integers (and promotes as NumPy does)."""
        return np.asarray(n_points)

    @staticmethod
    def to_numpy(values) -> np.ndarray:
        return np.asarray(values)

    @staticmethod
    def zeros(shape, like, dtype=None):
        return np.zeros(shape, dtype=like.dtype if dtype is None else dtype)

    where = staticmethod(np.where)
    sqrt = staticmethod(np.sqrt)
    arccos = staticmethod(np.arccos)
    concat = staticmethod(lambda arrays, axis: np.concatenate(arrays, axis=axis))
    take_along = staticmethod(lambda values, index, axis: np.take_along_axis(values, index, axis))


class _TorchOps:
    """The same operations for torch tensors (on the tensors' device, differentiable)."""

    def __init__(self):
        import torch
        self.torch = torch

    def asarray(self, values, like):
        if isinstance(values, self.torch.Tensor):
            return values.to(like.device)
        return self.torch.as_tensor(np.asarray(values), device=like.device)

    def counts(self, n_points, like):
        return self.asarray(n_points, like).to(like.dtype)

    @staticmethod
    def to_numpy(values) -> np.ndarray:
        return values.detach().cpu().numpy()

    def zeros(self, shape, like, dtype=None):
        dtype = like.dtype if dtype is None else getattr(self.torch, np.dtype(dtype).name)
        return self.torch.zeros(shape, dtype=dtype, device=like.device)

    def where(self, cond, a, b):
        return self.torch.where(cond, a, b)

    def sqrt(self, values):
        return self.torch.sqrt(values)

    def arccos(self, values):
        return self.torch.arccos(values)

    def concat(self, arrays, axis):
        return self.torch.cat(arrays, dim=axis)

    def take_along(self, values, index, axis):
        return self.torch.take_along_dim(values, index, dim=axis)


_NUMPY = _NumpyOps()
_TORCH = None


def namespace(values):
    """The operations for arrays like `values`: NumPy arrays or torch tensors."""
    global _TORCH
    if isinstance(values, np.ndarray):
        return _NUMPY
    if type(values).__module__.startswith("torch"):
        if _TORCH is None:
            _TORCH = _TorchOps()
        return _TORCH
    raise TypeError(f"expected a NumPy array or a torch tensor, got {type(values).__name__}")



# ---------------------------------------------------------------------- EvoGym's reported values
def reported(values):
    """What EvoGym's Python API returns for internal positions or velocities."""
    return (values / VOXEL_SIZE) * VOXEL_SIZE


def row_sum(values, n_points: np.ndarray):
    """Sum over the point axis (axis 1) of [N, P, ...] of each row's real points, left to
    right as EvoGym sums them."""
    ops = namespace(values)
    n_points = np.asarray(n_points)
    shape = (-1,) + (1,) * (values.ndim - 2)
    total = values[:, 0]
    for i in range(1, values.shape[1]):
        total = ops.where(ops.asarray(i < n_points, values).reshape(shape), total + values[:, i],
                          total)
    return total


def row_mean(values, n_points: np.ndarray):
    """Mean over the point axis (axis 1) of [N, P, ...], summed left to right as EvoGym does."""
    shape = (-1,) + (1,) * (values.ndim - 2)
    return row_sum(values, n_points) / namespace(values).counts(n_points, values).reshape(shape)


def center_of_mass(positions, n_points: np.ndarray):
    """Robot centre of mass [N, 2] from internal positions [N, P, 2], as EvoGym's tasks
    compute it (the mean of the reported positions)."""
    return row_mean(reported(positions), n_points)
