"""Compiled kernel of :mod:`arm4dof.controllers.velocity` (Cython, built at install; see setup.py).

The kernel loops over the leading batch axis B of C-ordered float64 arrays and sums every product in
the same order whatever B, so a simulation's numbers do not depend on the size of its batch.
"""

cimport numpy as cnp

from _arrays cimport dim, empty_f64, expect, f64
from _arrays cimport ARM4DOF_SOURCE_SHA256

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


def derivative_terms(xdd_cmd, jac_dot, qd_r, multiplier):
    """Right-hand side and linear cost of eq 52's exact derivative, ``(B, m)`` and ``(B, n)``, for
    ``(B, m)`` xdd*, ``(B, m, n)`` Jdot, ``(B, n)`` qd_r and ``(B, m)`` lambda of the first solve.

        b = xdd* - Jdot qd_r,   c = -Jdot^T lambda
    """
    cdef const double* xp = f64(xdd_cmd, 2, "xdd_cmd")
    cdef const double* jp = f64(jac_dot, 3, "jac_dot")
    cdef const double* qp = f64(qd_r, 2, "qd_r")
    cdef const double* lp = f64(multiplier, 2, "multiplier")
    cdef Py_ssize_t bsz = dim(jac_dot, 0), m = dim(jac_dot, 1), n = dim(jac_dot, 2), s, i, j
    expect(xdd_cmd, 0, bsz, "xdd_cmd")
    expect(xdd_cmd, 1, m, "xdd_cmd")
    expect(qd_r, 0, bsz, "qd_r")
    expect(qd_r, 1, n, "qd_r")
    expect(multiplier, 0, bsz, "multiplier")
    expect(multiplier, 1, m, "multiplier")
    rhs, offset = empty_f64(2, bsz, m), empty_f64(2, bsz, n)
    cdef double* rp = <double*> cnp.PyArray_DATA(rhs)
    cdef double* op = <double*> cnp.PyArray_DATA(offset)
    cdef double acc
    for s in range(bsz):
        for i in range(m):
            acc = 0.0
            for j in range(n):
                acc += jp[(s * m + i) * n + j] * qp[s * n + j]
            rp[s * m + i] = xp[s * m + i] - acc
        for j in range(n):
            acc = 0.0
            for i in range(m):
                acc += jp[(s * m + i) * n + j] * lp[s * m + i]
            op[s * n + j] = -acc
    return rhs, offset
