"""Small dense linear algebra for the compiled control kernels.

Numpy's per-call overhead on 6x6 systems costs more than the arithmetic, so the
kernels solve their symmetric positive-definite systems with this in-place Cholesky.
"""

from __future__ import annotations

import numba
import numpy as np

from core.types import FloatArray


@numba.njit(cache=True)
def cholesky_solve(A: FloatArray, b: FloatArray, x: FloatArray) -> None:
    """Solve A x = b for SPD A; A's lower triangle is overwritten with its factor L."""
    n = b.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        A[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            A[i, j] = s / A[j, j]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= A[i, k] * x[k]
        x[i] = s / A[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= A[k, i] * x[k]
        x[i] = s / A[i, i]
