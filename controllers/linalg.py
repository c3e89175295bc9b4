"""Small dense linear-algebra kernels shared by the controllers (numba, no allocation)."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def cholesky_lower(A, L, n):
    """Cholesky factor of the leading n × n block of the symmetric matrix ``A``: writes the
    lower triangle of L with A = L Lᵀ (reading only A's lower triangle; ``L`` may be ``A``
    itself, for an in-place factorisation). Returns False, with L partly written, when a
    pivot is not a finite positive number (A not positive definite)."""
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0 or not math.isfinite(d):
            return False
        d = math.sqrt(d)
        L[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * inv
    return True


@njit(cache=True)
def all_finite(a):
    """True when every value of the array ``a`` (any shape) is finite (no NaN or inf)."""
    for v in a.flat:
        if not math.isfinite(v):
            return False
    return True
