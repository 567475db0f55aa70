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


cdef inline bint may_be_near(double inverse_trace, double det, double trace, Py_ssize_t m, double bound) noexcept nogil:
    """Whether sigma < threshold cannot be ruled out for a symmetric PSD ``(m, m)`` G = J W^-1 J^T from its
    inverse's trace ``inverse_trace``, its determinant ``det`` and its trace ``trace`` (``bound`` = threshold^2):
    the bound sigma^2 >= 1 / tr(G^-1) fails (:func:`outside_unit_of`), or det G <= 1e-10 tr(G)^m, which every
    G of condition number >= 1e10 meets (det <= lambda_min tr^(m-1)): there the computed inverse of a
    rank-deficient G is rounding noise of any size, and its trace proves nothing. Then the caller finds G's
    least eigenvalue, which decides the damping exactly; a NaN anywhere counts as near."""
    cdef Py_ssize_t i
    cdef double scale = 1.0
    for i in range(m):
        scale *= trace
    return outside_unit_of(inverse_trace, bound) or not det > 1e-10 * scale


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


cdef inline bint pinv3_gram_at(const double* jac, const double* winv, Py_ssize_t n, double threshold, double* a,
                               double* inner, double* inv) noexcept nogil:
    """The undamped part of :func:`pinv3_prepare_at`: A = J W^-1 into ``a``, G = A J^T into ``inner`` and
    G^-1 into ``inv``; returns whether sigma < ``threshold`` cannot be ruled out (:func:`may_be_near`; then
    :func:`pinv3_damp_at` needs G's smallest eigenvalue)."""
    cdef Py_ssize_t i, j, k
    cdef double acc, trace
    right_mul_rows_at(jac, winv, 3, n, n, a)
    for i in range(3):
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += a[i * n + k] * jac[j * n + k]
            inner[i * 3 + j] = acc
            inner[j * 3 + i] = acc
    cdef double det = sym3_inverse_into(inner, inv, &trace)
    return may_be_near(trace, det, inner[0] + inner[4] + inner[8], 3, threshold * threshold)


cdef inline double pinv3_damp_at(const double* inner, double lam_min, double threshold, double max_damping,
                                 double* inv) noexcept nogil:
    """lambda^2 = :func:`sr_damping` of G's smallest eigenvalue ``lam_min``, and (G + lambda^2 I)^-1 into ``inv``."""
    cdef Py_ssize_t i
    cdef double trace, damping = sr_damping(lam_min, threshold, max_damping)
    cdef double shifted[9]
    for i in range(9):
        shifted[i] = inner[i]
    shifted[0] += damping
    shifted[4] += damping
    shifted[8] += damping
    sym3_inverse_into(shifted, inv, &trace)
    return damping


cdef inline double pinv3_prepare_at(const double* jac, const double* winv, Py_ssize_t n, double threshold,
                                    double max_damping, double* a, double* inner, double* inv) noexcept nogil:
    """Factor one member's 3-row J with a shared W (given as W^-1) for :func:`pinv_solve_at`; returns lambda^2.

        A = J W^-1 into ``a`` (3, n),   G = A J^T into ``inner`` (3, 3),   (G + lambda^2 I)^-1 into ``inv``

    lambda^2 is 0 unless :func:`may_be_near` cannot rule out sigma < ``threshold``; then it is
    :func:`sr_damping` of G's smallest eigenvalue (:func:`sym_min_eigenvalue_at`).
    """
    cdef double work[9]
    if pinv3_gram_at(jac, winv, n, threshold, a, inner, inv):
        return pinv3_damp_at(inner, sym_min_eigenvalue_at(inner, 3, work), threshold, max_damping, inv)
    return 0.0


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


# n x n members: a Cholesky factor, its inverse, the least eigenvalue, and the pseudoinverse's factor for any m.

cdef inline bint cholesky_at(const double* a, Py_ssize_t n, double* l) noexcept nogil:
    """Lower Cholesky factor L of one symmetric ``(n, n)`` A (lower triangle read; L's upper triangle zeroed)
    into ``l``; false if a pivot is not positive (NaN from there on, as the square root of a negative gives).

        L_jj = sqrt(A_jj - sum_k<j L_jk^2),   L_ij = (A_ij - sum_k<j L_ik L_jk) / L_jj   (i > j)
    """
    cdef Py_ssize_t i, j, k
    cdef double acc, d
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
        for i in range(j + 1, n):
            acc = 0.0
            for k in range(j):
                acc += l[i * n + k] * l[j * n + k]
            l[i * n + j] = (a[i * n + j] - acc) / d
    return ok


cdef inline double lower_inverse_at(const double* l, Py_ssize_t n, double* out) noexcept nogil:
    """``L^-1`` of one lower triangular ``(n, n)`` L into ``out`` (forward substitution on the identity's
    columns; upper triangle zero); returns ``|L^-1|_F^2``, which is ``tr((L L^T)^-1)``.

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
            out[i * n + j] = acc / l[i * n + i]
            frob += out[i * n + j] * out[i * n + j]
    return frob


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
    by :func:`cholesky_at`; ``work``: 2 n^2 floats. False if A is not positive definite (NaN entries then)."""
    cdef bint ok = cholesky_at(a, n, work)
    lower_inverse_at(work, n, work + n * n)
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


cdef inline double pinv_prepare_at(const double* jac, const double* winv, Py_ssize_t m, Py_ssize_t n,
                                   double threshold, double max_damping, double* a, double* inner, double* factor,
                                   double* work) noexcept nogil:
    """Factor one member's ``m``-row J with its W (given as W^-1) for :func:`pinv_solve_at` (``lower``);
    returns lambda^2. ``work``: 2 m^2 floats.

        A = J W^-1 into ``a`` (m, n),   G = A J^T into ``inner``,   L^-1 of G + lambda^2 I = L L^T into ``factor``

    lambda^2 is 0 unless :func:`may_be_near` (with tr(G^-1) = |L^-1|_F^2 and det G from L) cannot rule out
    sigma < ``threshold``; then it is :func:`sr_damping` of G's smallest eigenvalue (:func:`sym_min_eigenvalue_at`).
    """
    cdef Py_ssize_t i, j, k
    cdef double acc, damping = 0.0
    right_mul_rows_at(jac, winv, m, n, n, a)
    for i in range(m):
        for j in range(m):
            acc = 0.0
            for k in range(n):
                acc += a[i * n + k] * jac[j * n + k]
            inner[i * m + j] = acc
    cholesky_at(inner, m, work)
    cdef double det = 1.0, trace = 0.0
    for i in range(m):
        det *= work[i * m + i] * work[i * m + i]
        trace += inner[i * m + i]
    if may_be_near(lower_inverse_at(work, m, factor), det, trace, m, threshold * threshold):
        damping = sr_damping(sym_min_eigenvalue_at(inner, m, work), threshold, max_damping)
        for i in range(m * m):
            work[m * m + i] = inner[i]
        for i in range(m):
            work[m * m + i * m + i] += damping
        cholesky_at(work + m * m, m, work)
        lower_inverse_at(work, m, factor)
    return damping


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
