"""Small dense linear algebra, batched over a leading axis.

LAPACK through ``np.linalg`` pays a per-matrix overhead that dominates for the
3x3 and 4x4 systems of the controllers. The Cholesky factor, the triangular solves and the 3x3
closed forms, which the pseudoinverse of a 3-D task uses every step, are compiled kernels
(``controllers/_linalg.pyx``, built at install) that loop over the batch; the inverse of a
triangular factor loops over the matrix size n in Python while every operation runs over the
whole batch at once. Arrays are ``(B, n, n)`` matrices and ``(B, n, k)`` right-hand sides.

    A = L L^T                         (Cholesky, L lower triangular)
    L y = b,  L^T x = y               (forward and back substitution)
    A^-1 = adj(A) / det(A)            (3x3 symmetric, closed form: the pseudoinverse's inner matrix)
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from .compiled import kernels

_linalg = kernels("controllers._linalg")  # controllers/_linalg.pyx, compiled at install

__all__ = ["cholesky", "solve_lower", "solve_lower_t", "cho_solve", "cho_inverse", "matvec", "batch_eye",
           "inverse_lower", "sym3_inverse", "gram3_inverse", "outside_unit", "half_quadratic", "right_mul"]


@lru_cache(maxsize=64)
def batch_eye(b: int, n: int) -> NDArray:
    """The identity broadcast to ``(b, n, n)``, read-only and cached (a right-hand side)."""
    eye = np.eye(n)
    eye.flags.writeable = False
    return np.broadcast_to(eye, (b, n, n))


def cholesky(a: NDArray) -> NDArray:
    """Lower Cholesky factor of SPD matrices ``(B, n, n)``; NaN in rows that are not positive definite."""
    return _linalg.cholesky(np.ascontiguousarray(a, dtype=np.float64))


def solve_lower(chol: NDArray, b: NDArray) -> NDArray:
    """Solve ``L y = b`` by forward substitution; ``chol`` ``(B, n, n)`` or ``(n, n)``, ``b`` ``(B, n, k)``."""
    return _linalg.solve_lower(np.ascontiguousarray(chol, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64),
                               chol.ndim == 2)


def inverse_lower(chol: NDArray) -> NDArray:
    """``L^-1`` of lower triangular ``(B, n, n)``, C-ordered, by forward substitution on the identity,
    column-oriented: one division and one rank-1 update of the rows below per step."""
    n = chol.shape[-1]
    y = np.array(batch_eye(*chol.shape[:2]), order="C")  # a copy of the broadcast identity keeps its strides
    for i in range(n):
        y[:, i] /= chol[:, i, i, None]
        if i + 1 < n:
            y[:, i + 1:] -= chol[:, i + 1:, i, None] * y[:, i, None, :]
    return y


def solve_lower_t(chol: NDArray, y: NDArray) -> NDArray:
    """Solve ``L^T x = y`` by back substitution; shapes as :func:`solve_lower`."""
    return _linalg.solve_lower_t(np.ascontiguousarray(chol, dtype=np.float64),
                                 np.ascontiguousarray(y, dtype=np.float64), chol.ndim == 2)


def cho_solve(chol: NDArray, b: NDArray) -> NDArray:
    """Solve ``(L L^T) x = b`` with the lower Cholesky factor L; ``b`` ``(B, n, k)``."""
    return solve_lower_t(chol, solve_lower(chol, b))


def cho_inverse(chol: NDArray) -> NDArray:
    """``(L L^T)^-1`` from the lower Cholesky factor, symmetrised, ``(B, n, n)``."""
    inv = cho_solve(chol, batch_eye(*chol.shape[:2]))
    return 0.5 * (inv + np.swapaxes(inv, 1, 2))


def sym3_inverse(a: NDArray) -> NDArray:
    """Inverse of symmetric ``(B, 3, 3)`` in closed form, ``A^-1 = adj(A) / det(A)``, reading
    only the lower triangle; inf or NaN entries for a singular member instead of raising.

    One compiled pass, against a dozen whole-batch calls for :func:`cholesky` and
    :func:`inverse_lower`; its error grows with cond(A) rather than sqrt(cond(A)), which
    suits well-conditioned (damped) matrices such as the 3-D task's ``J W^-1 J^T``.
    """
    if a.ndim != 3 or a.shape[1:] != (3, 3):
        raise ValueError(f"sym3_inverse takes (B, 3, 3), got {a.shape}")
    return _linalg.sym3_inverse(np.ascontiguousarray(a, dtype=float))[0]


def gram3_inverse(a: NDArray, jac: NDArray, bound: float = 1.0) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """``G = A J^T`` for ``(B, 3, n)`` A and J whose product is symmetric (``A = J W^-1``), its
    closed-form inverse (as :func:`sym3_inverse`), ``tr(G^-1)`` and where the pseudoinverse's
    near-singularity test (``bound`` = threshold^2) cannot rule out sigma < threshold: ``bound tr(G^-1)``
    not inside (0, 1), NaN included, or det G <= 1e-10 tr(G)^3 (``may_be_near`` in ``_small_pinv.pxd``), in one
    compiled pass.

        G = A J^T,  G^-1 = adj(G) / det(G)

    Only G's lower triangle is computed; the upper one mirrors it. A and J must be C-ordered float64.
    """
    if a.ndim != 3 or a.shape[1] != 3 or a.shape != jac.shape:
        raise ValueError(f"gram3_inverse takes two (B, 3, n), got {a.shape} and {jac.shape}")
    return _linalg.gram3_inverse(a, jac, float(bound))


def outside_unit(trace: NDArray, bound: float) -> NDArray:
    """Where ``bound trace`` is not inside (0, 1), NaN included, ``(B,)`` (the pseudoinverse's
    near-singularity test on ``tr(G^-1)``; :func:`gram3_inverse` returns it for a 3-D task)."""
    return _linalg.outside_unit(np.ascontiguousarray(trace, dtype=np.float64), float(bound))


def half_quadratic(x: NDArray, weight: NDArray) -> NDArray:
    """``1/2 x^T W x`` per batch member for ``x`` ``(B, n)`` and a shared ``(n, n)`` W, ``(B,)``
    (C-ordered float64)."""
    return _linalg.half_quadratic(x, weight)


def matvec(a: NDArray, x: NDArray) -> NDArray:
    """``a x`` for stacks: ``(B, m, n) x (B, n) -> (B, m)`` (einsum: no BLAS call per matrix)."""
    return np.einsum("...mn,...n->...m", a, x)


def right_mul(a: NDArray, w: NDArray) -> NDArray:
    """``a w`` for a stack ``a`` ``(B, k, n)`` or ``(B, n)`` and one ``(n, n)`` matrix ``w`` (C-ordered float64).

    Each product is summed in the same order whatever B, so a simulation's numbers do not
    depend on the size of its batch (a BLAS call on the stacked rows would block by size).
    """
    if a.ndim == 2:
        return _linalg.right_mul(a[:, None, :], w)[:, 0, :]
    return _linalg.right_mul(a, w)
