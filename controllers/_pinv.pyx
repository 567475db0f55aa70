"""Compiled kernel of :mod:`arm4dof.controllers.pseudoinverse` (Cython, built at install; see setup.py).

The solve loops over the leading batch axis B of C-ordered float64 arrays and sums every product in
the same order whatever B, so a simulation's numbers do not depend on the size of its batch.
"""

cimport numpy as cnp

from _arrays cimport dim, empty_f64, expect, f64
from _arrays cimport ARM4DOF_SOURCE_SHA256

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


cdef inline void _multiplier_at(const double* jac, const double* factor, bint lower, const double* rhs,
                                const double* winv_c, bint has_offset, double* rhs_c, double* y, double* lam,
                                Py_ssize_t m, Py_ssize_t n) noexcept nogil:
    """One member's lambda = F (b + J W^-1 c) into ``lam``, ``F`` the inverse or ``L^-T L^-1``
    (``factor`` is ``L^-1`` when ``lower``); ``rhs_c`` and ``y`` are scratch rows of m."""
    cdef Py_ssize_t i, k
    cdef double acc
    for i in range(m):
        rhs_c[i] = rhs[i]
        if has_offset:
            acc = 0.0
            for k in range(n):
                acc += jac[i * n + k] * winv_c[k]
            rhs_c[i] += acc
    for i in range(m):
        acc = 0.0
        for k in range(m):
            acc += factor[i * m + k] * rhs_c[k]
        y[i] = acc
    for i in range(m):
        if lower:  # L^-T y
            acc = 0.0
            for k in range(m):
                acc += factor[k * m + i] * y[k]
            lam[i] = acc
        else:
            lam[i] = y[i]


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
    cdef double acc
    for s in range(b):
        _multiplier_at(jp + s * m * n, fp + s * m * m, lower, bp + s * m, cp + s * n if has_offset else cp,
                       has_offset, sp, sp + m, lp + s * m, m, n)
        for j in range(n):
            acc = 0.0
            for i in range(m):
                acc += ap[(s * m + i) * n + j] * lp[s * m + i]
            xp[s * n + j] = acc - cp[s * n + j] if has_offset else acc
    return x, lam
