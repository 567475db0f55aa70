# Small dense algebra shared by the kernel modules (cimported, compiled into each): one batch member at a
# time, on raw pointers to C-ordered float64 rows. Each function sums in a fixed order, so a member's
# numbers do not depend on the batch it is in.

from libc.math cimport acos, cos, fabs, sqrt

cdef extern from *:
    """
    #define ARM4DOF_TWO_PI_3 2.0943951023931954923
    """
    const double ARM4DOF_TWO_PI_3


cdef inline void sym3_inverse_into(const double* m, double* o, double* trace) noexcept nogil:
    """``G^-1`` of a symmetric 3x3 G (lower triangle read) into ``o`` and its trace into ``trace[0]``.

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


cdef inline double sym3_min_eigenvalue(const double* m) noexcept nogil:
    """The smallest eigenvalue of a symmetric 3x3 G (lower triangle read), in closed form.

    With q = tr(G) / 3, p = sqrt(tr((G - q I)^2) / 6) and r = det((G - q I) / p) / 2 in [-1, 1], the
    eigenvalues are q + 2 p cos(acos(r) / 3 + 2 pi k / 3); k = 1 is the smallest. Its error is of the
    order of the rounding of G's largest entry, absolute.
    """
    cdef double a = m[0], b = m[3], c = m[6], d = m[4], e = m[7], f = m[8]
    cdef double off = b * b + c * c + e * e
    cdef double q = (a + d + f) / 3.0
    cdef double aq = a - q, dq = d - q, fq = f - q
    cdef double p = sqrt((aq * aq + dq * dq + fq * fq + 2.0 * off) / 6.0)
    if not p > 0.0:  # a multiple of the identity (or NaN)
        return q
    aq, dq, fq, b, c, e = aq / p, dq / p, fq / p, b / p, c / p, e / p
    cdef double r = 0.5 * (aq * (dq * fq - e * e) - b * (b * fq - e * c) + c * (b * e - dq * c))
    if r < -1.0:
        r = -1.0
    elif r > 1.0:
        r = 1.0
    return q + 2.0 * p * cos(acos(r) / 3.0 + ARM4DOF_TWO_PI_3)


cdef inline double sr_damping(double lam_min, double threshold, double max_damping) noexcept nogil:
    """Damped least squares' lambda^2 for the smallest eigenvalue ``lam_min`` of J W^-1 J^T:

        sigma = sqrt(max(lam_min, 0)),   lambda^2 = (1 - min(sigma / threshold, 1)^2) max_damping^2

    (a NaN ``lam_min`` gives NaN)."""
    if lam_min < 0.0:
        lam_min = 0.0
    cdef double ratio = sqrt(lam_min) / threshold
    if ratio > 1.0:
        ratio = 1.0
    return (1.0 - ratio * ratio) * max_damping * max_damping


cdef inline bint outside_unit_of(double trace, double bound) noexcept nogil:
    """Whether ``bound trace`` is not inside (0, 1) (NaN: outside): where sigma^2 >= 1 / tr(G^-1) cannot
    rule out sigma < threshold (``bound`` = threshold^2)."""
    cdef double scaled = trace * bound
    return not (scaled > 0.0 and scaled < 1.0)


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


cdef inline double pinv3_prepare_at(const double* jac, const double* winv, Py_ssize_t n, double threshold,
                                    double max_damping, double* a, double* inner, double* inv) noexcept nogil:
    """Factor one member's 3-row J with a shared W (given as W^-1) for :func:`pinv_solve_at`; returns lambda^2.

        A = J W^-1 into ``a`` (3, n),   G = A J^T into ``inner`` (3, 3),   (G + lambda^2 I)^-1 into ``inv``

    lambda^2 is 0 unless the trace bound sigma^2 >= 1 / tr(G^-1) leaves sigma < ``threshold`` possible;
    then it is :func:`sr_damping` of G's smallest eigenvalue.
    """
    cdef Py_ssize_t i, j, k
    cdef double acc, trace, damping = 0.0
    cdef double shifted[9]
    right_mul_rows_at(jac, winv, 3, n, n, a)
    for i in range(3):
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += a[i * n + k] * jac[j * n + k]
            inner[i * 3 + j] = acc
            inner[j * 3 + i] = acc
    sym3_inverse_into(inner, inv, &trace)
    if outside_unit_of(trace, threshold * threshold):
        damping = sr_damping(sym3_min_eigenvalue(inner), threshold, max_damping)
        for i in range(9):
            shifted[i] = inner[i]
        shifted[0] += damping
        shifted[4] += damping
        shifted[8] += damping
        sym3_inverse_into(shifted, inv, &trace)
    return damping


cdef inline void pinv_multiplier_at(const double* jac, const double* factor, bint lower, const double* rhs,
                                    const double* winv_c, double* rhs_c, double* y, double* lam,
                                    Py_ssize_t m, Py_ssize_t n) noexcept nogil:
    """One member's lambda = F (b + J W^-1 c) into ``lam``, ``F`` the inverse or ``L^-T L^-1`` (``factor``
    is ``L^-1`` when ``lower``), ``winv_c`` NULL for c = 0; ``rhs_c`` and ``y`` are scratch rows of m."""
    cdef Py_ssize_t i, k
    cdef double acc
    for i in range(m):
        rhs_c[i] = rhs[i]
        if winv_c != NULL:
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


cdef inline void pinv_solve_at(const double* a, const double* jac, const double* factor, bint lower,
                               const double* rhs, const double* winv_c, double* scratch, double* x, double* lam,
                               Py_ssize_t m, Py_ssize_t n) noexcept nogil:
    """One member of ``min 1/2 x^T W x + c^T x s.t. J x = b`` on a factored system (``scratch``: 2 m floats):

        lambda = F (b + J W^-1 c),   x = A^T lambda - W^-1 c      (``winv_c`` NULL: c = 0)
    """
    cdef Py_ssize_t i, j
    cdef double acc
    pinv_multiplier_at(jac, factor, lower, rhs, winv_c, scratch, scratch + m, lam, m, n)
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += a[i * n + j] * lam[i]
        x[j] = acc - winv_c[j] if winv_c != NULL else acc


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
