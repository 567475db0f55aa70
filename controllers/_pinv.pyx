"""Compiled kernel of :mod:`arm4dof.controllers.pseudoinverse` (Cython, built at install; see setup.py).

The solve loops over the leading batch axis B of C-ordered float64 arrays and sums every product in
the same order whatever B, so a simulation's numbers do not depend on the size of its batch.
"""

cimport numpy as cnp

from _arrays cimport dim, empty_f64, expect, f64
from _small cimport sym_min_eigenvalue_at
from _small_pinv cimport pinv3_prepare_at, pinv_solve_at, sr_damping
from _arrays cimport ARM4DOF_SOURCE_SHA256

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


def solve(a, jac, factor, bint lower, rhs, winv_c):
    """``(x, lambda)``, ``(B, n)`` and ``(B, m)``, for ``(B, m, n)`` A = J W^-1 and J, the ``(B, m, m)``
    factor of the inner matrix (its inverse, or ``L^-1`` when ``lower``), ``(B, m)`` b and ``(B, n)``
    W^-1 c (an array with no rows: c = 0).

        lambda = F (b + J W^-1 c),  F = inverse or L^-T L^-1,   x = A^T lambda - W^-1 c
    """
    cdef const double* ap = f64(a, 3, "a")
    cdef const double* jp = f64(jac, 3, "jac")
    cdef const double* fp = f64(factor, 3, "factor")
    cdef const double* bp = f64(rhs, 2, "rhs")
    cdef const double* cp = f64(winv_c, 2, "winv_c")
    cdef Py_ssize_t b = dim(a, 0), m = dim(a, 1), n = dim(a, 2), s, i, j
    cdef bint has_offset = dim(winv_c, 0) > 0
    for i in range(3):
        expect(jac, i, dim(a, i), "jac (as a)")
    expect(factor, 0, b, "factor")
    expect(factor, 1, m, "factor")
    expect(factor, 2, m, "factor")
    expect(rhs, 0, b, "rhs")
    expect(rhs, 1, m, "rhs")
    if has_offset:
        expect(winv_c, 0, b, "winv_c")
        expect(winv_c, 1, n, "winv_c")
    x, lam, scratch = empty_f64(2, b, n), empty_f64(2, b, m), empty_f64(1, 2 * m)
    cdef double* xp = <double*> cnp.PyArray_DATA(x)
    cdef double* lp = <double*> cnp.PyArray_DATA(lam)
    cdef double* sp = <double*> cnp.PyArray_DATA(scratch)
    for s in range(b):
        pinv_solve_at(ap + s * m * n, jp + s * m * n, fp + s * m * m, lower, bp + s * m,
                      cp + s * n if has_offset else NULL, sp, xp + s * n, lp + s * m, m, n)
    return x, lam


def prepare3(jac, winv, double threshold, double max_damping):
    """``(A, G, F, lambda^2)`` for ``(B, 3, n)`` J and one ``(n, n)`` W^-1: ``(B, 3, n)`` A = J W^-1,
    ``(B, 3, 3)`` G = A J^T, ``(B, 3, 3)`` F = (G + lambda^2 I)^-1 and ``(B,)`` lambda^2, the damping of
    each member (0 away from a singular J; see ``pinv3_prepare_at`` in ``_small.pxd``)."""
    cdef const double* jp = f64(jac, 3, "jac")
    cdef const double* wp = f64(winv, 2, "winv")
    cdef Py_ssize_t b = dim(jac, 0), n = dim(jac, 2), s
    expect(jac, 1, 3, "jac")
    expect(winv, 0, n, "winv")
    expect(winv, 1, n, "winv")
    a, inner, inv, damping = empty_f64(3, b, 3, n), empty_f64(3, b, 3, 3), empty_f64(3, b, 3, 3), empty_f64(1, b)
    cdef double* ap = <double*> cnp.PyArray_DATA(a)
    cdef double* gp = <double*> cnp.PyArray_DATA(inner)
    cdef double* ip = <double*> cnp.PyArray_DATA(inv)
    cdef double* dp = <double*> cnp.PyArray_DATA(damping)
    for s in range(b):
        dp[s] = pinv3_prepare_at(jp + s * 3 * n, wp, n, threshold, max_damping, ap + s * 3 * n, gp + s * 9, ip + s * 9)
    return a, inner, inv, damping


def sym_min_eigenvalue(a):
    """The smallest eigenvalue of each symmetric ``(B, n, n)`` A (lower triangle read), ``(B,)``, by cyclic
    Jacobi rotations (``sym_min_eigenvalue_at`` in ``_small.pxd``): what :func:`damping_of` damps."""
    cdef const double* ap = f64(a, 3, "a")
    cdef Py_ssize_t b = dim(a, 0), n = dim(a, 1), s
    expect(a, 2, n, "a")
    out, work = empty_f64(1, b), empty_f64(1, n * n)
    cdef double* op = <double*> cnp.PyArray_DATA(out)
    cdef double* wp = <double*> cnp.PyArray_DATA(work)
    for s in range(b):
        op[s] = sym_min_eigenvalue_at(ap + s * n * n, n, wp)
    return out


def damping_of(inner, double threshold, double max_damping):
    """lambda^2 ``(B,)`` of damped least squares for ``(B, m, m)`` symmetric G = J W^-1 J^T (lower triangle
    read): ``sr_damping`` of each G's least eigenvalue (:func:`sym_min_eigenvalue`), the rule every criterion
    uses."""
    out = sym_min_eigenvalue(inner)
    cdef double* op = <double*> cnp.PyArray_DATA(out)
    cdef Py_ssize_t s
    for s in range(dim(out, 0)):
        op[s] = sr_damping(op[s], threshold, max_damping)
    return out
