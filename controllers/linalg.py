"""Small dense linear algebra, batched over a leading axis, in elementwise numpy.

LAPACK through ``np.linalg`` pays a per-matrix overhead that dominates for the
3x3 and 4x4 systems of the controllers; here each algorithm loops over the
matrix size n (in Python, generic in n) while every operation runs over the
whole batch at once. Arrays are ``(B, n, n)`` matrices and ``(B, n, k)`` right-hand sides.

    A = L L^T                         (Cholesky, L lower triangular)
    L y = b,  L^T x = y               (forward and back substitution)
    A^-1 = adj(A) / det(A)            (3x3 symmetric, closed form: the pseudoinverse's inner matrix)
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

__all__ = ["cholesky", "solve_lower", "solve_lower_t", "cho_solve", "cho_inverse", "matvec", "batch_eye",
           "inverse_lower", "sym3_inverse"]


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


#: Lower-triangle entries (a, b, c, d, e, f) of a flattened symmetric 3x3 ``[[a, ., .], [b, d, .], [c, e, f]]``.
_SYM3_LOWER = np.array([0, 3, 6, 4, 7, 8])
#: Cofactors of that matrix, ``(d f - e e, c e - b f, b e - c d, a f - c c, b c - a e, a d - b b)``, as
#: ``s[P] * s[Q] - s[R] * s[S]`` over the six entries ``s`` (the adjugate's lower triangle, same order).
_SYM3_COFACTOR = np.array([[3, 2, 1, 0, 1, 0], [5, 4, 4, 5, 2, 3], [4, 1, 2, 2, 0, 1], [4, 5, 3, 2, 4, 1]])
#: The six entries back to a full row-major 3x3.
_SYM3_FULL = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])


def sym3_inverse(a: NDArray) -> NDArray:
    """Inverse of symmetric ``(B, 3, 3)`` in closed form, ``A^-1 = adj(A) / det(A)``, reading
    only the lower triangle; inf or NaN entries for a singular member instead of raising.

    A handful of whole-batch operations, against a dozen for :func:`cholesky` and
    :func:`inverse_lower`; its error grows with cond(A) rather than sqrt(cond(A)), which
    suits well-conditioned (damped) matrices such as the 3-D task's ``J W^-1 J^T``.
    """
    b = a.shape[0]
    if a.shape[1:] != (3, 3):
        raise ValueError(f"sym3_inverse takes (B, 3, 3), got {a.shape}")
    flat = a.reshape(b, 9)
    factors = flat[:, _SYM3_LOWER[_SYM3_COFACTOR]]  # (B, 4, 6): P, Q, R, S in one gather
    adj = factors[:, 0] * factors[:, 1]
    adj -= factors[:, 2] * factors[:, 3]
    with np.errstate(invalid="ignore", divide="ignore"):
        det = np.einsum("bi,bi->b", flat[:, _SYM3_LOWER[:3]], adj[:, :3])  # first column against its cofactors
        adj /= det[:, None]
    return adj[:, _SYM3_FULL].reshape(b, 3, 3)


def matvec(a: NDArray, x: NDArray) -> NDArray:
    """``a x`` for stacks: ``(B, m, n) x (B, n) -> (B, m)`` (einsum: no BLAS call per matrix)."""
    return np.einsum("...mn,...n->...m", a, x)
