# The singularity-robust weighted pseudoinverse of one batch member, shared by the kernel modules
# (cimported, compiled into each): the damping rule, the factor of J W^-1 J^T for m = 3 and any m, and the
# solve with a linear cost. Built on the member algebra of _small.pxd; the same fixed order of sums.

from libc.math cimport fabs, sqrt

from _small cimport cholesky_at, lower_inverse_at, right_mul_rows_at, sym3_inverse_into, sym_min_eigenvalue_at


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


