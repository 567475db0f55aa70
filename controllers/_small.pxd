# Small dense algebra shared by the kernel modules (cimported, compiled into each): one batch member at a
# time, on raw pointers to C-ordered float64 rows. Each function sums in a fixed order, so a member's
# numbers do not depend on the batch it is in.

from libc.math cimport fabs, sqrt


cdef inline double sym3_inverse_into(const double* m, double* o, double* trace) noexcept nogil:
    """``G^-1`` of a symmetric 3x3 G (lower triangle read) into ``o`` and its trace into ``trace[0]``; returns det G.

        G^-1 = adj(G) / det(G)
    """
    cdef double a = m[0], b = m[3], c = m[6], d = m[4], e = m[7], f = m[8]
    cdef double c0 = d * f - e * e, c1 = c * e - b * f, c2 = b * e - c * d  # the adjugate's lower triangle
    cdef double c3 = a * f - c * c, c4 = b * c - a * e, c5 = a * d - b * b
    cdef double det = a * c0 + b * c1 + c * c2
    o[0], o[4], o[8] = c0 / det, c3 / det, c5 / det
    o[3] = o[1] = c1 / det
    o[6] = o[2] = c2 / det
    o[7] = o[5] = c4 / det
    trace[0] = (c0 + c3 + c5) / det
    return det


cdef inline double sym_min_eigenvalue_at(const double* a, Py_ssize_t n, double* work) noexcept nogil:
    """The smallest eigenvalue of one symmetric ``(n, n)`` A (lower triangle read) by cyclic Jacobi rotations
    on a copy in ``work`` (n^2 floats): each rotation zeroes one off-diagonal pair, sweeps repeat until the
    off-diagonal part is below 1e-18 of the diagonal's norm (at most 50 sweeps). A NaN entry gives NaN.

        A <- R^T A R,  R the rotation in plane (p, q) by t = tan(phi), t^2 + 2 theta t - 1 = 0,
        theta = (A_qq - A_pp) / (2 A_pq), the root of smaller magnitude
    """
    cdef Py_ssize_t i, j, k, p, q, sweep
    cdef double off, diag, theta, t, c, s, x, y, least
    for i in range(n):
        for j in range(i + 1):
            work[i * n + j] = a[i * n + j]
            work[j * n + i] = a[i * n + j]
    for sweep in range(50):
        off, diag = 0.0, 0.0
        for i in range(n):
            diag += work[i * n + i] * work[i * n + i]
            for j in range(i):
                off += work[i * n + j] * work[i * n + j]
        if off != off or diag != diag:  # a NaN entry
            return off + diag
        if not off > 1e-36 * diag:  # converged
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                if work[p * n + q] == 0.0:
                    continue
                theta = (work[q * n + q] - work[p * n + p]) / (2.0 * work[p * n + q])
                t = 1.0 / (fabs(theta) + sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):  # columns p, q of A R
                    x, y = work[k * n + p], work[k * n + q]
                    work[k * n + p], work[k * n + q] = c * x - s * y, s * x + c * y
                for k in range(n):  # rows p, q of R^T (A R)
                    x, y = work[p * n + k], work[q * n + k]
                    work[p * n + k], work[q * n + k] = c * x - s * y, s * x + c * y
                work[p * n + q] = work[q * n + p] = 0.0  # what the rotation zeroes, up to rounding
    least = work[0]
    for i in range(1, n):
        if work[i * n + i] < least:
            least = work[i * n + i]
    return least


cdef inline void task_feedback_at(const double* x_ref, const double* xd_ref, const double* xdd_ref,
                                  const double* x, const double* xd, double half_h, double kx, double kd,
                                  double kp, double* xd_cmd, double* xdd_cmd) noexcept nogil:
    """The tip feedback of one member, three rows each, xd_ref(t - h/2) = xd_ref - h/2 xdd_ref:

        xd* = xd_ref(t - h/2) + k_x (x_ref - x),   xdd* = xdd_ref + k_d (xd_ref(t - h/2) - xd) + k_p (x_ref - x)
    """
    cdef Py_ssize_t i
    cdef double lagged, error
    for i in range(3):
        lagged = xd_ref[i] - half_h * xdd_ref[i]  # the reference velocity at t - h/2
        error = x_ref[i] - x[i]
        xd_cmd[i] = lagged + kx * error
        xdd_cmd[i] = xdd_ref[i] + kd * (lagged - xd[i]) + kp * error


cdef inline double half_quadratic_at(const double* x, const double* w, Py_ssize_t n) noexcept nogil:
    """1/2 x^T W x of one member (W ``(n, n)``), summed row by row."""
    cdef Py_ssize_t i, j
    cdef double acc = 0.0, row
    for i in range(n):
        row = 0.0
        for j in range(n):
            row += w[i * n + j] * x[j]
        acc += x[i] * row
    return 0.5 * acc


cdef inline void right_mul_rows_at(const double* a, const double* w, Py_ssize_t k, Py_ssize_t n, Py_ssize_t p,
                                   double* out) noexcept nogil:
    """``a w`` into ``out`` ``(k, p)`` for ``k`` rows ``a`` ``(k, n)`` and ``(n, p)`` w, each entry summed over n
    in order."""
    cdef Py_ssize_t i, m, j
    cdef double x
    for i in range(k * p):
        out[i] = 0.0
    for i in range(k):
        for m in range(n):
            x = a[i * n + m]
            for j in range(p):
                out[i * p + j] += x * w[m * p + j]


# n x n members: a Cholesky factor, its inverse and the SPD inverse.

cdef inline bint cholesky_into(const double* a, Py_ssize_t n, double* l, double* recip) noexcept nogil:
    """Lower Cholesky factor L of one symmetric ``(n, n)`` A (lower triangle read; L's upper triangle zeroed)
    into ``l``; false if a pivot is not positive (NaN from there on, as the square root of a negative gives).
    With ``recip`` (n floats, else NULL) also 1 / L_jj into it, a column's entries then multiplied by that
    rather than divided by L_jj (one division a column; within an ulp of the quotient).

        L_jj = sqrt(A_jj - sum_k<j L_jk^2),   L_ij = (A_ij - sum_k<j L_ik L_jk) / L_jj   (i > j)
    """
    cdef Py_ssize_t i, j, k
    cdef double acc, d, r = 0.0
    cdef bint ok = True
    for i in range(n * n):
        l[i] = 0.0
    for j in range(n):
        acc = 0.0
        for k in range(j):
            acc += l[j * n + k] * l[j * n + k]
        d = sqrt(a[j * n + j] - acc)
        ok = ok and d > 0.0
        l[j * n + j] = d
        if recip != NULL:
            r = 1.0 / d
            recip[j] = r
        for i in range(j + 1, n):
            acc = 0.0
            for k in range(j):
                acc += l[i * n + k] * l[j * n + k]
            l[i * n + j] = (a[i * n + j] - acc) * r if recip != NULL else (a[i * n + j] - acc) / d
    return ok


cdef inline bint cholesky_at(const double* a, Py_ssize_t n, double* l) noexcept nogil:
    """:func:`cholesky_into` dividing by each pivot (no reciprocals)."""
    return cholesky_into(a, n, l, NULL)


cdef inline double lower_inverse_into(const double* l, const double* recip, Py_ssize_t n, double* out) noexcept nogil:
    """``L^-1`` of one lower triangular ``(n, n)`` L into ``out`` (forward substitution on the identity's
    columns; upper triangle zero); returns ``|L^-1|_F^2``, which is ``tr((L L^T)^-1)``. With ``recip``
    (1 / L_ii, from :func:`cholesky_into`; else NULL) a row is multiplied by it rather than divided by L_ii.

        X_jj = 1 / L_jj,   X_ij = -(sum_j<=k<i L_ik X_kj) / L_ii   (i > j)
    """
    cdef Py_ssize_t i, j, k
    cdef double acc, frob = 0.0
    for i in range(n):
        for j in range(n):
            if j > i:
                out[i * n + j] = 0.0
                continue
            acc = 1.0 if i == j else 0.0
            for k in range(j, i):
                acc -= l[i * n + k] * out[k * n + j]
            out[i * n + j] = acc * recip[i] if recip != NULL else acc / l[i * n + i]
            frob += out[i * n + j] * out[i * n + j]
    return frob


cdef inline double lower_inverse_at(const double* l, Py_ssize_t n, double* out) noexcept nogil:
    """:func:`lower_inverse_into` dividing by each diagonal entry (no reciprocals)."""
    return lower_inverse_into(l, NULL, n, out)


cdef inline void gram_of_lower_inverse_at(const double* linv, Py_ssize_t n, double* out) noexcept nogil:
    """``(L L^T)^-1 = L^-T L^-1`` into ``out`` ``(n, n)`` from ``L^-1`` (exactly symmetric: each entry summed once)."""
    cdef Py_ssize_t i, j, k
    cdef double acc
    for i in range(n):
        for j in range(i + 1):
            acc = 0.0
            for k in range(i, n):  # L^-1 is lower triangular: rows k >= max(i, j) = i
                acc += linv[k * n + i] * linv[k * n + j]
            out[i * n + j] = acc
            out[j * n + i] = acc


cdef inline bint spd_inverse_at(const double* a, Py_ssize_t n, double* work, double* out) noexcept nogil:
    """``A^-1 = L^-T L^-1`` of one symmetric positive definite ``(n, n)`` A (lower triangle read) into ``out``
    by :func:`cholesky_into` with reciprocal pivots (n divisions in all); ``work``: 2 n^2 + n floats. False if
    A is not positive definite (NaN entries then)."""
    cdef bint ok = cholesky_into(a, n, work, work + 2 * n * n)
    lower_inverse_into(work, work + 2 * n * n, n, work + n * n)
    gram_of_lower_inverse_at(work + n * n, n, out)
    return ok


cdef inline double dot_at(const double* x, const double* y, Py_ssize_t n) noexcept nogil:
    """x^T y of two rows of n, summed in order."""
    cdef Py_ssize_t i
    cdef double acc = 0.0
    for i in range(n):
        acc += x[i] * y[i]
    return acc


cdef inline void drift_rhs_at(const double* xdd_cmd, const double* jac_dot, const double* qd, Py_ssize_t n,
                              double* rhs) noexcept nogil:
    """The task's acceleration right-hand side ``b = xdd* - Jdot qd`` (3) of one member, each row of the
    ``(3, n)`` Jdot by :func:`dot_at`."""
    cdef Py_ssize_t i
    for i in range(3):
        rhs[i] = xdd_cmd[i] - dot_at(jac_dot + i * n, qd, n)


cdef inline void matvec_at(const double* a, const double* x, Py_ssize_t m, Py_ssize_t n, double* out) noexcept nogil:
    """``a x`` into ``out`` (m) for one ``(m, n)`` a, each row by :func:`dot_at`."""
    cdef Py_ssize_t i
    for i in range(m):
        out[i] = dot_at(a + i * n, x, n)


cdef inline double lu_factor_at(double* a, Py_ssize_t n, Py_ssize_t* piv) noexcept nogil:
    """LU factorisation with partial pivoting of one ``(n, n)`` matrix, in place: P A = L U.

    ``a`` then holds U on and above the diagonal and L (unit diagonal, not stored) below it; ``piv[k]`` is the
    row swapped with row k at step k (the first row of largest |entry| in column k, as LAPACK's getrf picks).
    Returns det A = sign(P) prod diag(U): 0 when a column has no nonzero pivot (the factor then cannot solve;
    that column is left uneliminated), NaN for NaN entries.
    """
    cdef Py_ssize_t i, j, k, p
    cdef double det = 1.0, big, v, pivot, factor
    for k in range(n):
        p, big = k, fabs(a[k * n + k])
        for i in range(k + 1, n):
            v = fabs(a[i * n + k])
            if v > big:
                p, big = i, v
        piv[k] = p
        if p != k:
            for j in range(n):
                a[k * n + j], a[p * n + j] = a[p * n + j], a[k * n + j]
            det = -det
        pivot = a[k * n + k]
        det *= pivot
        if pivot == 0.0:
            continue
        for i in range(k + 1, n):
            factor = a[i * n + k] / pivot
            a[i * n + k] = factor
            for j in range(k + 1, n):
                a[i * n + j] -= factor * a[k * n + j]
    return det


cdef inline void lu_solve_at(const double* lu, const Py_ssize_t* piv, Py_ssize_t n, double* x) noexcept nogil:
    """Solve A x = b in place (``x`` holds b on entry) with :func:`lu_factor_at`'s factor of A: the row swaps,
    then L y = P b forwards and U x = y backwards."""
    cdef Py_ssize_t i, j, k
    cdef double acc
    for k in range(n):
        if piv[k] != k:
            x[k], x[piv[k]] = x[piv[k]], x[k]
    for i in range(n):
        acc = x[i]
        for j in range(i):
            acc -= lu[i * n + j] * x[j]
        x[i] = acc
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for j in range(i + 1, n):
            acc -= lu[i * n + j] * x[j]
        x[i] = acc / lu[i * n + i]
