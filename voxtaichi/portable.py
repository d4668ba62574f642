"""Floating-point kernels whose results are the same on every CPU.

A closed-loop episode is chaotic: one ulp in one action becomes a different fitness a few
hundred env steps later. NumPy picks its transcendental kernels per CPU at run time
(`np.exp`, `np.tanh`, `np.log`, `np.sin`: an AVX-512 kernel on one x86-64 machine, an AVX2
or SSE one on another, each rounding differently in the last bit), and its reductions
(`einsum`, `matmul`, BLAS) may sum in an order that depends on the vector width. Measured on
an AVX-512 machine against the same run with `NPY_DISABLE_CPU_FEATURES="X86_V3 X86_V4"`:
`np.exp` differs on 4.6% of 200,000 arguments and the closed-loop fitness of random
controllers in the 14th digit (`tests/test_portable.py` reproduces both).

Everything here is built from IEEE-754 operations that are correctly rounded by definition
and that NumPy never fuses or reorders: elementwise `+ - * /`, `rint`, `ldexp`, comparisons.
Their results are therefore bit-identical on any IEEE-754 machine and any NumPy build
(x86-64 with or without AVX-512, ARM), whatever kernels NumPy dispatches.

What is not portable says which kernels it ran on: ``torch_capability``.
"""

from __future__ import annotations

import numpy as np

_INV_LN2 = 1.4426950408889634          # 1 / ln 2
_LN2_HI = 6.93147180369123816490e-01   # ln 2 rounded to 32 significant bits: n * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10   # ln 2 - _LN2_HI
_EXP_MAX = 709.782712893384            # exp overflows above
_EXP_MIN = -745.1332191019412          # exp underflows to 0 below
# Taylor coefficients 1/k! for k = 13 .. 0: on |r| <= ln(2)/2 the truncation error is below
# 1e-17 relative; measured against 120-bit exp on 23,000 arguments the error is below 1.1 ulp
# (largest 1.09; rounding in Horner's steps).
_EXP_TAYLOR = tuple(1.0 / np.prod(np.arange(1, k + 1, dtype=np.float64)) for k in range(13, -1, -1))


def exp(x) -> np.ndarray:
    """e**x in float64, the same bits on every CPU (within 1.1 ulp of the true value).

    Range reduction x = n ln2 + r with |r| <= ln(2)/2 (Cody and Waite: ln 2 split in two so
    that n * ln2_hi is exact), a degree-13 Taylor polynomial in Horner form for e**r, and
    an exact scaling by 2**n. Overflow gives inf, underflow 0 (through subnormals), NaN NaN.
    """
    x = np.asarray(x, dtype=np.float64)
    clipped = np.clip(np.nan_to_num(x, nan=0.0), _EXP_MIN - 1.0, _EXP_MAX + 1.0)
    n = np.rint(clipped * _INV_LN2)
    r = (clipped - n * _LN2_HI) - n * _LN2_LO
    p = np.full_like(r, _EXP_TAYLOR[0])
    for c in _EXP_TAYLOR[1:]:
        p = p * r + c
    with np.errstate(over="ignore", under="ignore"):   # beyond float64: inf or 0, as exp
        out = np.ldexp(p, n.astype(np.int32))
    out = np.where(clipped > _EXP_MAX, np.inf, np.where(clipped < _EXP_MIN, 0.0, out))
    return np.where(np.isnan(x), np.nan, out)


def sigmoid(z) -> np.ndarray:
    """1 / (1 + e**-z) in float64, the same bits on every CPU."""
    return 1.0 / (1.0 + exp(-np.asarray(z, dtype=np.float64)))


def batched_matvec(matrices_t: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """out[n, i] = sum_j M[n, i, j] v[n, j], summed over j in order 0, 1, 2, ...

    Args:
        matrices_t: float [J, N, I], the matrices with the summed axis first
            (`np.moveaxis(M, 2, 0)`, made contiguous once by the caller).
        vectors: float [N, J].

    Returns:
        float [N, I]: each entry a left-to-right sum of J correctly rounded products, so its
        bits do not depend on the CPU's vector width.
    """
    total = matrices_t[0] * vectors[:, 0, None]
    for j in range(1, matrices_t.shape[0]):
        total += matrices_t[j] * vectors[:, j, None]     # in place: one temporary per term
    return total


def torch_capability() -> str:
    """The CPU kernels torch dispatches to here ('DEFAULT', 'AVX2', 'AVX512', ...). Gradient
    training rounds differently on each (docs/landscape.md), so its records name them."""
    import torch

    return torch.backends.cpu.get_cpu_capability()
