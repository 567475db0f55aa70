"""Compiled kernels of :mod:`arm4dof.controllers.linalg` (Cython, built at install; see setup.py).

Each kernel loops over the leading batch axis B of C-ordered float64 arrays and sums every product in
the same order whatever B, so a simulation's numbers do not depend on the size of its batch.
"""

cimport numpy as cnp

from _arrays cimport ARM4DOF_SOURCE_SHA256, dim, empty_bool, empty_f64, expect, f64, f64_out
from _small cimport cholesky_at, half_quadratic_at, right_mul_rows_at, sym3_inverse_into
from _small_pinv cimport may_be_near, outside_unit_of

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()


def sym3_inverse(g):
    """``(G^-1, tr(G^-1))`` of symmetric ``(B, 3, 3)`` G (lower triangle read), ``(B, 3, 3)`` and ``(B,)``."""
    cdef const double* gp = f64(g, 3, "g")
    expect(g, 1, 3, "g")
    expect(g, 2, 3, "g")
    cdef Py_ssize_t b = dim(g, 0), s
    inv, trace = empty_f64(3, b, 3, 3), empty_f64(1, b)
    cdef double* ip = f64_out(inv, 3, "inv")
    cdef double* tp = f64_out(trace, 1, "trace")
    for s in range(b):
        sym3_inverse_into(gp + 9 * s, ip + 9 * s, tp + s)
    return inv, trace


cdef inline void _outside_unit_into(const double* trace, double bound, cnp.npy_bool* out, Py_ssize_t b) noexcept nogil:
    cdef Py_ssize_t s
    for s in range(b):
        out[s] = outside_unit_of(trace[s], bound)


def outside_unit(trace, double bound):
    """Where ``bound trace[s]`` is not inside (0, 1), NaN included, ``(B,)`` bool."""
    cdef const double* tp = f64(trace, 1, "trace")
    cdef Py_ssize_t b = dim(trace, 0)
    out = empty_bool(b)
    _outside_unit_into(tp, bound, <cnp.npy_bool*> cnp.PyArray_DATA(out), b)
    return out


def gram3_inverse(a, jac, double bound):
    """``(G, G^-1, tr(G^-1), near)`` for ``G = A J^T`` of ``(B, 3, n)`` A and J whose product is
    symmetric (only G's lower triangle is summed; the upper one mirrors it), ``near`` where ``may_be_near``
    (``_small.pxd``, with ``bound`` = threshold^2) cannot rule out a smallest singular value below the
    threshold."""
    cdef const double* ap = f64(a, 3, "a")
    cdef const double* jp = f64(jac, 3, "jac")
    cdef Py_ssize_t b = dim(a, 0), n = dim(a, 2), s, i, j, k
    expect(a, 1, 3, "a")
    for i in range(3):
        expect(jac, i, dim(a, i), "jac (as a)")
    gram, inv, trace, near = empty_f64(3, b, 3, 3), empty_f64(3, b, 3, 3), empty_f64(1, b), empty_bool(b)
    cdef double* gp = <double*> cnp.PyArray_DATA(gram)
    cdef double* ip = <double*> cnp.PyArray_DATA(inv)
    cdef double* tp = <double*> cnp.PyArray_DATA(trace)
    cdef cnp.npy_bool* np_ = <cnp.npy_bool*> cnp.PyArray_DATA(near)
    cdef double acc, det
    for s in range(b):
        for i in range(3):
            for j in range(i + 1):
                acc = 0.0
                for k in range(n):
                    acc += ap[(s * 3 + i) * n + k] * jp[(s * 3 + j) * n + k]
                gp[s * 9 + i * 3 + j] = acc
                gp[s * 9 + j * 3 + i] = acc
        det = sym3_inverse_into(gp + 9 * s, ip + 9 * s, tp + s)
        np_[s] = may_be_near(tp[s], det, gp[s * 9] + gp[s * 9 + 4] + gp[s * 9 + 8], 3, bound)
    return gram, inv, trace, near


def half_quadratic(x, weight):
    """``1/2 x[s]^T W x[s]`` for ``(B, n)`` x and one ``(n, n)`` W, ``(B,)``."""
    cdef const double* xp = f64(x, 2, "x")
    cdef const double* wp = f64(weight, 2, "weight")
    cdef Py_ssize_t b = dim(x, 0), n = dim(x, 1), s, i, j
    expect(weight, 0, n, "weight")
    expect(weight, 1, n, "weight")
    out = empty_f64(1, b)
    cdef double* op = <double*> cnp.PyArray_DATA(out)
    for s in range(b):
        op[s] = half_quadratic_at(xp + s * n, wp, n)
    return out


def right_mul(a, w):
    """``a[s] w`` for ``(B, k, n)`` a and one ``(n, p)`` w, ``(B, k, p)``; each entry sums over n in order."""
    cdef const double* ap = f64(a, 3, "a")
    cdef const double* wp = f64(w, 2, "w")
    cdef Py_ssize_t b = dim(a, 0), k = dim(a, 1), n = dim(a, 2), p = dim(w, 1), s
    expect(w, 0, n, "w")
    out = empty_f64(3, b, k, p)
    cdef double* op = <double*> cnp.PyArray_DATA(out)
    for s in range(b):
        right_mul_rows_at(ap + s * k * n, wp, k, n, p, op + s * k * p)
    return out


def cholesky(a):
    """Lower Cholesky factor L of each SPD ``(B, n, n)`` A (``A = L L^T``, lower triangle of A read);
    NaN from the first pivot that is not positive on, as the square root of a negative number gives.

        L_jj = sqrt(A_jj - sum_k<j L_jk^2),   L_ij = (A_ij - sum_k<j L_ik L_jk) / L_jj   (i > j)
    """
    cdef const double* ap = f64(a, 3, "a")
    cdef Py_ssize_t b = dim(a, 0), n = dim(a, 1), s
    expect(a, 2, n, "a")
    out = empty_f64(3, b, n, n)
    cdef double* lp = <double*> cnp.PyArray_DATA(out)
    for s in range(b):
        cholesky_at(ap + s * n * n, n, lp + s * n * n)
    return out


cdef int _check_factor(object chol, bint shared, Py_ssize_t b, Py_ssize_t n) except -1:
    """A triangular factor's extents against its right-hand side's ``(b, n, k)``."""
    if not shared:
        expect(chol, 0, b, "chol (as rhs)")
    expect(chol, 1 - shared, n, "chol (as rhs)")
    expect(chol, 2 - shared, n, "chol (as rhs)")
    return 0


def solve_lower(chol, rhs, bint shared):
    """``y`` with ``L y = b`` by forward substitution, for lower triangular L ``(B, n, n)`` (``(n, n)`` when
    ``shared``: one L for every member) and ``b`` ``(B, n, k)``.

        y_i = (b_i - sum_j<i L_ij y_j) / L_ii
    """
    cdef const double* lp = f64(chol, 2 if shared else 3, "chol")
    cdef const double* bp = f64(rhs, 3, "rhs")
    cdef Py_ssize_t b = dim(rhs, 0), n = dim(rhs, 1), m = dim(rhs, 2), s, i, j, c, lb, yb
    _check_factor(chol, shared, b, n)
    out = empty_f64(3, b, n, m)
    cdef double* yp = <double*> cnp.PyArray_DATA(out)
    cdef double acc
    for s in range(b):
        lb, yb = 0 if shared else s * n * n, s * n * m
        for i in range(n):
            for c in range(m):
                acc = 0.0
                for j in range(i):
                    acc += lp[lb + i * n + j] * yp[yb + j * m + c]
                yp[yb + i * m + c] = (bp[yb + i * m + c] - acc) / lp[lb + i * n + i]
    return out


def solve_lower_t(chol, rhs, bint shared):
    """``x`` with ``L^T x = y`` by back substitution; arguments as :func:`solve_lower`.

        x_i = (y_i - sum_j>i L_ji x_j) / L_ii
    """
    cdef const double* lp = f64(chol, 2 if shared else 3, "chol")
    cdef const double* yp = f64(rhs, 3, "rhs")
    cdef Py_ssize_t b = dim(rhs, 0), n = dim(rhs, 1), m = dim(rhs, 2), s, i, j, c, lb, xb
    _check_factor(chol, shared, b, n)
    out = empty_f64(3, b, n, m)
    cdef double* xp = <double*> cnp.PyArray_DATA(out)
    cdef double acc
    for s in range(b):
        lb, xb = 0 if shared else s * n * n, s * n * m
        for i in range(n - 1, -1, -1):
            for c in range(m):
                acc = 0.0
                for j in range(i + 1, n):
                    acc += lp[lb + j * n + i] * xp[xb + j * m + c]
                xp[xb + i * m + c] = (yp[xb + i * m + c] - acc) / lp[lb + i * n + i]
    return out
