"""Elementwise math that gives the same bits on every x86-64 machine, for the references.

numpy picks SIMD kernels by the CPU it runs on: `np.arccos` and `np.arctan2` (among others, not
`np.sin` and `np.cos`) have AVX-512 versions, and `np.linalg.solve` runs OpenBLAS's LAPACK, whose
kernels differ between CPU families. Their results differ in the last bits from one machine to
the next, and through the reference so do `bench`'s metrics, which a golden file keeps bit for bit.
These take the C library's scalar functions, and spell the 2 × 2 solve out in elementwise steps.
`tests/test_golden.py` runs bench under other kernels to check that nothing else depends on them.
"""

from __future__ import annotations

import math

import numpy as np

_ACOS = np.frompyfunc(math.acos, 1, 1)
_ATAN2 = np.frompyfunc(math.atan2, 2, 1)


def arccos(x: np.ndarray) -> np.ndarray:
    """arccos [rad] of each element of x (in [-1, 1])."""
    return np.asarray(_ACOS(np.asarray(x, dtype=float)), dtype=float)


def arctan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The angle [rad] of each point (x, y), in [-π, π]."""
    return np.asarray(_ATAN2(np.asarray(y, dtype=float), np.asarray(x, dtype=float)), dtype=float)


def solve_2x2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x (..., 2) with a x = b for a (..., 2, 2), b (..., 2): LU with partial pivoting, in the order of
    LAPACK's dgesv (the multiplier through the pivot's reciprocal, then two substitutions)."""
    swap = np.abs(a[..., 1, 0]) > np.abs(a[..., 0, 0])
    first, second = np.where(swap[..., None], a[..., 1, :], a[..., 0, :]), np.where(swap[..., None], a[..., 0, :], a[..., 1, :])
    b0, b1 = np.where(swap, b[..., 1], b[..., 0]), np.where(swap, b[..., 0], b[..., 1])
    multiplier = second[..., 0] * (1.0 / first[..., 0])
    x1 = (b1 - multiplier * b0) / (second[..., 1] - multiplier * first[..., 1])
    x0 = (b0 - first[..., 1] * x1) / first[..., 0]
    return np.stack([x0, x1], axis=-1)
