"""Numba kernels for symmetric matrices in LAPACK upper banded storage
``ab[bw + i - j, j] = A[i, j]`` (``j - bw <= i <= j``), as ``scipy.linalg.cholesky_banded`` takes.
"""
import numpy as np
from numba import njit


@njit(cache=True)
def matvec(ab, x):
    """``A x``."""
    w, n = ab.shape
    bw = w - 1
    y = np.zeros(n)
    for j in range(n):
        y[j] += ab[bw, j] * x[j]
        for i in range(max(0, j - bw), j):
            v = ab[bw + i - j, j]
            y[i] += v * x[j]
            y[j] += v * x[i]
    return y
