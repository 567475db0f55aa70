"""Small dense linear algebra, batched over a leading axis, in elementwise numpy.

LAPACK through ``np.linalg`` pays a per-matrix overhead that dominates for the
3x3 and 4x4 systems of the controllers; here each algorithm loops over the
matrix size n (in Python, generic in n) while every operation runs over the
whole batch at once. Arrays are ``(B, n, n)`` matrices and ``(B, n, k)`` right-hand sides.

    A = L L^T                         (Cholesky, L lower triangular)
    L y = b,  L^T x = y               (forward and back substitution)
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

__all__ = ["cholesky", "solve_lower", "solve_lower_t", "cho_solve", "cho_inverse", "matvec", "batch_eye",
           "inverse_lower"]


@lru_cache(maxsize=64)
def batch_eye(b: int, n: int) -> NDArray:
    """The identity broadcast to ``(b, n, n)``, read-only and cached (a right-hand side)."""
    eye = np.eye(n)
    eye.flags.writeable = False
    return np.broadcast_to(eye, (b, n, n))


def cholesky(a: NDArray) -> NDArray:
    """Lower Cholesky factor of SPD matrices ``(B, n, n)``; NaN in rows that are not positive definite."""
    n = a.shape[-1]
    chol = np.zeros(a.shape)
    with np.errstate(invalid="ignore"):
        for j in range(n):
            row = chol[:, j, :j]
            d = np.sqrt(a[:, j, j] - np.einsum("bk,bk->b", row, row) if j else a[:, 0, 0])
            chol[:, j, j] = d
            if j + 1 < n:
                below = a[:, j + 1:, j] - np.einsum("bik,bk->bi", chol[:, j + 1:, :j], row) if j else a[:, 1:, 0]
                chol[:, j + 1:, j] = below / d[:, None]
    return chol


def solve_lower(chol: NDArray, b: NDArray) -> NDArray:
    """Solve ``L y = b`` by forward substitution; ``chol`` ``(B, n, n)`` or ``(n, n)``, ``b`` ``(B, n, k)``."""
    if chol.ndim == 2:
        chol = np.broadcast_to(chol, (b.shape[0],) + chol.shape)
    y = np.empty(b.shape)
    for i in range(b.shape[1]):
        acc = b[:, i] - np.einsum("bk,bkj->bj", chol[:, i, :i], y[:, :i]) if i else b[:, i]
        y[:, i] = acc / chol[:, i, i, None]
    return y


def inverse_lower(chol: NDArray) -> NDArray:
    """``L^-1`` of lower triangular ``(B, n, n)``, by forward substitution on the identity,
    column-oriented: one division and one rank-1 update of the rows below per step."""
    n = chol.shape[-1]
    y = np.array(batch_eye(*chol.shape[:2]))
    for i in range(n):
        y[:, i] /= chol[:, i, i, None]
        if i + 1 < n:
            y[:, i + 1:] -= chol[:, i + 1:, i, None] * y[:, i, None, :]
    return y


def solve_lower_t(chol: NDArray, y: NDArray) -> NDArray:
    """Solve ``L^T x = y`` by back substitution; shapes as :func:`solve_lower`."""
    if chol.ndim == 2:
        chol = np.broadcast_to(chol, (y.shape[0],) + chol.shape)
    n = y.shape[1]
    x = np.empty(y.shape)
    for i in range(n - 1, -1, -1):
        acc = y[:, i] - np.einsum("bk,bkj->bj", chol[:, i + 1:, i], x[:, i + 1:]) if i + 1 < n else y[:, i]
        x[:, i] = acc / chol[:, i, i, None]
    return x


def cho_solve(chol: NDArray, b: NDArray) -> NDArray:
    """Solve ``(L L^T) x = b`` with the lower Cholesky factor L; ``b`` ``(B, n, k)``."""
    return solve_lower_t(chol, solve_lower(chol, b))


def cho_inverse(chol: NDArray) -> NDArray:
    """``(L L^T)^-1`` from the lower Cholesky factor, symmetrised, ``(B, n, n)``."""
    inv = cho_solve(chol, batch_eye(*chol.shape[:2]))
    return 0.5 * (inv + np.swapaxes(inv, 1, 2))


def matvec(a: NDArray, x: NDArray) -> NDArray:
    """``a x`` for stacks: ``(B, m, n) x (B, n) -> (B, m)`` (einsum: no BLAS call per matrix)."""
    return np.einsum("...mn,...n->...m", a, x)
