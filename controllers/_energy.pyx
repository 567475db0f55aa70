"""Compiled kernels of :mod:`arm4dof.controllers.energy` (Cython, built at install; see setup.py).

One control step of the energy criteria (eqs 64-74) for every batch member in one pass: the QP's build
from the state's flat buffer (fields at the :class:`~arm4dof.controllers.layout.Offsets`) and its exact
three-case solve. Every member is computed on its own, in the same order whatever B; scratch is
allocated once per call (on the stack for the paper's 4 joints, whose member loops are then compiled at
that constant length).
"""

cimport numpy as cnp
from libc.math cimport fabs

from cpython.ref cimport PyObject, Py_INCREF, Py_XDECREF

from _drive cimport drive_after
from _arrays cimport dim, empty_bool, empty_f64, expect, f64, ref_rows, rows_or_null, state_buffer
from _small cimport (dot_at, drift_rhs_at, half_quadratic_at, matvec_at, right_mul_rows_at, spd_inverse_at,
                     task_feedback_at)
from _small_pinv cimport may_be_near, pinv3_prepare_at, pinv_prepare_at, pinv_solve_at
from _arrays cimport ARM4DOF_SOURCE_SHA256

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)

# Case of the minimiser (module docstring of energy.py): Q+, Q- or the kink p^T Q = 0.
DEF PLUS = 1
DEF MINUS = -1
DEF KINK = 0
# Largest bound tr(G4) tr(G4^-1) on the condition number of the kink's 4-row system for which the kink is
# taken from the 3-row factor (:func:`_kink_on_factor`): within 1e-12 relative of the 4-row solve below it
# (random QPs against a 50-digit solve; the paper's reach has at most 5.5e2), the 4-row solve above.
DEF KINK_CONDITION = 1e3
# Floats of a 4-joint member's scratch on the stack (:func:`_paper_members_at`; checked at import).
DEF PAPER_FLOATS = 264


cdef struct Fields:
    # Where the fields the QP reads start in the state buffer (Offsets of B members).
    Py_ssize_t qd, mass, jac, jac_dot, bias, passive, tip, tip_velocity


cdef struct Gains:
    # The controller's constants: h/2 [s], k_d [1/s], k_p [1/s^2], kappa [kg m^2], k_n [1/s].
    double half_h, kd, kp, kappa, k_n


cdef struct Inputs:
    # A step's checked arguments (:func:`_inputs`): B members of n joints, the buffer and where its fields
    # are, h D_implicit, the (B, 3) reference rows, W, w, the barrier's (B, n) cost (NULL: none), the gains.
    Py_ssize_t b, n
    const double* buf
    Fields at
    const double* h_damping
    const double* x_ref
    const double* xd_ref
    const double* xdd_ref
    Py_ssize_t x_step  # member s's reference rows at s times these (ref_rows)
    Py_ssize_t xd_step
    Py_ssize_t xdd_step
    const double* weight
    const double* w
    const double* limit
    Gains g


cdef inline void _problem_at(const Inputs* inp, Py_ssize_t s, Py_ssize_t n, double* work, double* a, double* rhs,
                             double* minv, double* minv_drift, double* p, double* c) noexcept nogil:
    """Member ``s``'s QP of eqs 64 and 67 (``inp.limit`` NULL: no barrier cost), ``work`` 3 n^2 + 2 n + 6 floats:

        M' = M + h D,  D = bias - passive,  A = J M'^-1,  b = xdd* - Jdot qd + J M'^-1 D,
        p = w qd,  c = kappa (k_n qd - M'^-1 D) + limit
    """
    cdef Py_ssize_t i, j
    cdef const double* buf = inp.buf
    cdef const double* qd = buf + inp.at.qd + s * n
    cdef const double* jac = buf + inp.at.jac + s * 3 * n
    cdef double* mass = work
    cdef double* drift = work + 3 * n * n + n  # after M' and the inverse's work (2 n^2 + n)
    cdef double* xdd = drift + n
    for i in range(n * n):
        mass[i] = buf[inp.at.mass + s * n * n + i]
    for i in range(n):
        mass[i * n + i] += inp.h_damping[i]
        drift[i] = buf[inp.at.bias + s * n + i] - buf[inp.at.passive + s * n + i]
    spd_inverse_at(mass, n, work + n * n, minv)
    matvec_at(minv, drift, n, n, minv_drift)
    right_mul_rows_at(jac, minv, 3, n, n, a)
    task_feedback_at(inp.x_ref + inp.x_step * s, inp.xd_ref + inp.xd_step * s, inp.xdd_ref + inp.xdd_step * s,
                     buf + inp.at.tip + 3 * s,
                     buf + inp.at.tip_velocity + 3 * s, inp.g.half_h, 0.0, inp.g.kd, inp.g.kp, xdd + 3, xdd)
    drift_rhs_at(xdd, buf + inp.at.jac_dot + s * 3 * n, qd, n, rhs)
    for i in range(3):
        rhs[i] += dot_at(jac + i * n, minv_drift, n)
    for j in range(n):
        p[j] = inp.w[j] * qd[j]
        c[j] = inp.g.kappa * (inp.g.k_n * qd[j] - minv_drift[j])
        if inp.limit != NULL:
            c[j] += inp.limit[s * n + j]


cdef inline void _weighted_at(const double* weight, const double* minv, double kappa, Py_ssize_t n,
                              double* out) noexcept nogil:
    """W' = W + kappa M'^-1 (eq 74's term in the weight)."""
    cdef Py_ssize_t i
    for i in range(n * n):
        out[i] = weight[i] + kappa * minv[i]


cdef inline void _winv_offset(const double* winv, const double* c, const double* p, double sign, Py_ssize_t n,
                              double* tmp, double* out) noexcept nogil:
    """``W^-1 (c + sign p)`` (the rows summed as ``v W^-1``, W^-1 symmetric)."""
    cdef Py_ssize_t i
    for i in range(n):
        tmp[i] = c[i] + sign * p[i]
    right_mul_rows_at(tmp, winv, 1, n, n, out)


cdef inline double _sym3_det(const double* g) noexcept nogil:
    """det G of a symmetric 3x3 G (lower triangle read), expanded along its first column."""
    return (g[0] * (g[4] * g[8] - g[7] * g[7]) + g[3] * (g[6] * g[7] - g[3] * g[8])
            + g[6] * (g[3] * g[7] - g[6] * g[4]))


cdef inline bint _kink_on_factor(const double* inner, const double* inv, const double* lam_plus,
                                 const double* lam_minus, double plus, double minus, const double* p,
                                 const double* winv, Py_ssize_t n, double threshold) noexcept nogil:
    """Whether the kink may be taken from the undamped 3-row factor (``inner`` = G, ``inv`` = G^-1): the
    kink's 4-row G4 = [A; p^T] W^-1 [A; p^T]^T is not near a singularity (:func:`may_be_near`) and its
    condition number is below :data:`KINK_CONDITION` (bounded by tr(G4) tr(G4^-1)). Both from the solves
    of the costs c + p and c - p (multipliers ``lam_plus``, ``lam_minus``; ``plus`` = p^T Q+, ``minus`` =
    p^T Q-) by the Schur complement of G in G4 (u = A W^-1 p, d = p^T W^-1 p; the cost c + sigma p's solve
    is Q_c + sigma Q_p, so Q_p = (Q+ - Q-) / 2):

        s = d - u^T G^-1 u = -p^T Q_p = (p^T Q- - p^T Q+) / 2,   G^-1 u = (lambda+ - lambda-) / 2,
        det G4 = s det G,   tr(G4^-1) = tr(G^-1) + (1 + |G^-1 u|^2) / s,   tr G4 = tr G + d
    """
    cdef Py_ssize_t i
    cdef double schur = 0.5 * (minus - plus), norm2 = 0.0, x
    for i in range(3):
        x = 0.5 * (lam_plus[i] - lam_minus[i])
        norm2 += x * x
    cdef double inverse_trace = inv[0] + inv[4] + inv[8] + (1.0 + norm2) / schur
    cdef double trace = inner[0] + inner[4] + inner[8] + 2.0 * half_quadratic_at(p, winv, n)
    return (not may_be_near(inverse_trace, _sym3_det(inner) * schur, trace, 4, threshold * threshold)
            and trace * inverse_trace < KINK_CONDITION)


cdef inline int _kink_rows_at(const double* a, const double* rhs, const double* winv, const double* p, const double* c,
                              Py_ssize_t m, Py_ssize_t n, double threshold, double max_damping, double* work,
                              double* q, double* damping) noexcept nogil:
    """The kink as its own system: the solve with the row p^T Q = 0 added to A Q = b (m + 1 rows,
    ``pinv_prepare_at``: Cholesky, |L^-1|_F^2 test, Jacobi, damped by the same rule). Returns KINK."""
    cdef Py_ssize_t k = m + 1, i, j
    cdef double* aw = work
    cdef double* inner = aw + k * n
    cdef double* factor = inner + k * k
    cdef double* scratch = factor + k * k  # 2 k^2: prepare's, then the solve's 2 k
    cdef double* lam = scratch + 2 * k * k
    cdef double* winv_c = lam + k
    cdef double* rows = winv_c + n  # the kink's A and b
    for i in range(m * n):
        rows[i] = a[i]
    for j in range(n):
        rows[m * n + j] = p[j]
    for i in range(m):
        rows[k * n + i] = rhs[i]
    rows[k * n + m] = 0.0
    damping[0] = pinv_prepare_at(rows, winv, k, n, threshold, max_damping, aw, inner, factor, scratch)
    right_mul_rows_at(c, winv, 1, n, n, winv_c)
    pinv_solve_at(aw, rows, factor, True, rows + k * n, winv_c, scratch, q, lam, k, n)
    return KINK


cdef inline int _solve_at(const double* a, const double* rhs, const double* winv, const double* p, const double* c,
                          Py_ssize_t m, Py_ssize_t n, double threshold, double max_damping, double* work, double* q,
                          double* damping) noexcept nogil:
    """One member's exact minimiser of 1/2 Q^T W Q + c^T Q + |p^T Q| s.t. A Q = b (``winv`` its W^-1) into
    ``q``, its lambda^2 into ``damping[0]``; returns the case. ``work``: :func:`_solve_work` floats.

    Q+ and Q- share one factorisation (``pinv3_prepare_at`` for m = 3, else ``pinv_prepare_at``). Q+ if
    p^T Q+ >= 0, else Q- if p^T Q- <= 0, else the kink p^T Q = 0. The solves of the costs c + sigma p on one
    factor are affine in sigma, so the minimiser on the same rows with p^T Q = 0 added is the point of the
    segment from Q- to Q+ where p^T Q = 0 (both weights in (0, 1)),

        Q0 = (p^T Q- Q+ - p^T Q+ Q-) / (p^T Q- - p^T Q+)

    which is the kink when neither system is damped. It is taken for m = 3 with the factor undamped and the
    kink's 4-row system neither near a singularity nor ill-conditioned (:func:`_kink_on_factor`; the weights
    come from p^T Q+- and lose digits as the 4-row system's condition grows). Otherwise the 4-row system is
    solved and damped on its own (:func:`_kink_rows_at`).
    """
    cdef Py_ssize_t k = m + 1, j
    cdef double* aw = work
    cdef double* inner = aw + k * n
    cdef double* factor = inner + k * k
    cdef double* scratch = factor + k * k  # 2 k^2: prepare's, then the solves' 2 k
    cdef double* lam = scratch + 2 * k * k
    cdef double* lam_minus = lam + k
    cdef double* tmp = lam_minus + k
    cdef double* winv_c = tmp + n
    cdef double* minus = winv_c + n
    cdef bint three = m == 3
    if three:
        damping[0] = pinv3_prepare_at(a, winv, n, threshold, max_damping, aw, inner, factor)
    else:
        damping[0] = pinv_prepare_at(a, winv, m, n, threshold, max_damping, aw, inner, factor, scratch)
    _winv_offset(winv, c, p, 1.0, n, tmp, winv_c)
    pinv_solve_at(aw, a, factor, not three, rhs, winv_c, scratch, q, lam, m, n)
    cdef double plus_rate = dot_at(p, q, n), minus_rate
    if plus_rate >= 0.0:
        return PLUS
    _winv_offset(winv, c, p, -1.0, n, tmp, winv_c)
    pinv_solve_at(aw, a, factor, not three, rhs, winv_c, scratch, minus, lam_minus, m, n)
    minus_rate = dot_at(p, minus, n)
    if minus_rate <= 0.0:
        for j in range(n):
            q[j] = minus[j]
        return MINUS
    if three and damping[0] == 0.0 and _kink_on_factor(inner, factor, lam, lam_minus, plus_rate, minus_rate, p, winv,
                                                       n, threshold):
        for j in range(n):
            q[j] = (minus_rate * q[j] - plus_rate * minus[j]) / (minus_rate - plus_rate)
        return KINK
    return _kink_rows_at(a, rhs, winv, p, c, m, n, threshold, max_damping, work, q, damping)


cdef inline Py_ssize_t _solve_work(Py_ssize_t m, Py_ssize_t n) noexcept nogil:
    """Floats of :func:`_solve_at`'s ``work`` (also :func:`_kink_rows_at`'s)."""
    return (m + 1) * n + 4 * (m + 1) * (m + 1) + 2 * (m + 1) + 3 * n + (m + 1) * (n + 1)


cdef inline double _eq64_at(const double* q, const double* weight, const double* p, Py_ssize_t n) noexcept nogil:
    """Eq 64: 1/2 Q^T W Q + |p^T Q|."""
    return half_quadratic_at(q, weight, n) + fabs(dot_at(p, q, n))


cdef inline cnp.ndarray _empty_i64(cnp.npy_intp b):
    """A new int64 array of shape ``(b,)``."""
    return cnp.PyArray_EMPTY(1, &b, cnp.NPY_INT64, 0)


# The Fields of the last Offsets read, and that Offsets object, whose reference is held here so that its
# address cannot be reused while it is the one compared with.
cdef Fields _last_fields
cdef PyObject* _last_at = NULL


cdef inline Fields _fields(object at) except *:
    """The offsets the QP reads (``at`` checked by ``state_buffer``), read once per Offsets object: a
    NamedTuple is immutable."""
    global _last_fields, _last_at
    if <PyObject*> at == _last_at:
        return _last_fields
    cdef Fields f
    f.qd, f.mass, f.jac, f.jac_dot = at.qd, at.mass, at.jac, at.jac_dot
    f.bias, f.passive, f.tip, f.tip_velocity = at.bias_nm, at.passive_nm, at.tip_m, at.tip_velocity_m_s
    Py_INCREF(at)
    Py_XDECREF(_last_at)
    _last_fields, _last_at = f, <PyObject*> at
    return f


cdef Inputs _inputs(object buffer, object at, Py_ssize_t batch, object h_damping, object x_ref, object xd_ref,
                   object xdd_ref, double half_h, double kd, double kp, object weight, object w, double kappa,
                   double k_n, object limit) except *:
    """A step's arguments, checked: each a C-contiguous float64 array but the reference rows, ``(B, 3)`` at any
    row stride (``ref_rows``), W ``(n, n)``, w ``(n,)`` and the barrier's cost ``(B, n)`` or without rows
    (none), n from ``h_damping``."""
    cdef Inputs inp
    inp.h_damping = f64(h_damping, 1, "h_damping")
    inp.weight, inp.w = f64(weight, 2, "weight"), f64(w, 1, "w")
    inp.b, inp.n = batch, dim(h_damping, 0)
    if inp.n < 1:
        raise ValueError("h_damping must have one entry per joint, got none")
    inp.x_ref = ref_rows(x_ref, inp.b, "x_ref (as batch)", &inp.x_step)
    inp.xd_ref = ref_rows(xd_ref, inp.b, "xd_ref (as batch)", &inp.xd_step)
    inp.xdd_ref = ref_rows(xdd_ref, inp.b, "xdd_ref (as batch)", &inp.xdd_step)
    expect(weight, 0, inp.n, "weight (as h_damping)")
    expect(weight, 1, inp.n, "weight (as h_damping)")
    expect(w, 0, inp.n, "w (as h_damping)")
    inp.limit = rows_or_null(limit, inp.b, inp.n, "limit")
    inp.buf = state_buffer(buffer, at, inp.b, inp.n)
    inp.at = _fields(at)
    inp.g = Gains(half_h, kd, kp, kappa, k_n)
    return inp


cdef struct Member:
    # One member's rows in the step's scratch: its QP (A, b, M'^-1 D, p, c, M'^-1, W', W'^-1), the build's
    # work (:func:`_problem_at`) and the solve's (:func:`_solve_at`).
    double* a
    double* rhs
    double* drift
    double* p
    double* c
    double* minv
    double* wprime
    double* winv
    double* work
    double* solve


cdef inline Py_ssize_t _MEMBER_FLOATS(Py_ssize_t n) noexcept nogil:
    """Floats of a :c:type:`Member` before its solve's work."""
    return 3 * n + 3 + 3 * n + 3 * n * n + (3 * n * n + 2 * n + 6)


cdef inline Member _member(double* wk, Py_ssize_t n) noexcept nogil:
    """The :c:type:`Member` rows carved from ``wk`` (:func:`_MEMBER_FLOATS` floats, then the solve's)."""
    cdef Member m
    m.a = wk
    m.rhs = m.a + 3 * n
    m.drift = m.rhs + 3
    m.p = m.drift + n
    m.c = m.p + n
    m.minv = m.c + n
    m.wprime = m.minv + n * n
    m.winv = m.wprime + n * n
    m.work = m.winv + n * n
    m.solve = m.work + 3 * n * n + 2 * n + 6
    return m


cdef inline int _member_at(const Inputs* inp, Py_ssize_t s, Py_ssize_t n, const Member* mem, bint shared,
                           double threshold, double max_damping, double* q, double* qdd, double* criterion,
                           double* damping) noexcept nogil:
    """Member ``s``'s step into its rows of the results (``n`` joints; ``shared``: ``mem.winv`` already holds
    W^-1, kappa = 0): the QP's build, its solve, eq 74 and eq 64's value; returns the case."""
    cdef Py_ssize_t i
    _problem_at(inp, s, n, mem.work, mem.a, mem.rhs, mem.minv, mem.drift, mem.p, mem.c)
    if not shared:
        _weighted_at(inp.weight, mem.minv, inp.g.kappa, n, mem.wprime)
        spd_inverse_at(mem.wprime, n, mem.work, mem.winv)
    cdef int case = _solve_at(mem.a, mem.rhs, mem.winv, mem.p, mem.c, 3, n, threshold, max_damping, mem.solve, q,
                              damping)
    matvec_at(mem.minv, q, n, n, qdd)
    for i in range(n):
        qdd[i] -= mem.drift[i]  # eq 74
    criterion[0] = _eq64_at(q, inp.weight, mem.p, n)
    return case


cdef struct Results:
    # A step's result rows: Q and qdd (B, n), the criterion, lambda^2 and the case (B,).
    double* q
    double* qdd
    double* criterion
    double* damping
    cnp.int64_t* case


cdef inline void _members_at(const Inputs* inp, Py_ssize_t n, const Member* mem, double threshold, double max_damping,
                             const Results* out) noexcept nogil:
    """Every member's :func:`_member_at` in turn (``n`` joints) into ``out``, in ``mem``'s scratch."""
    cdef Py_ssize_t s
    cdef bint shared = inp.g.kappa == 0.0
    if shared:  # W' = W for every member: one inverse
        spd_inverse_at(inp.weight, n, mem.work, mem.winv)
    for s in range(inp.b):
        out.case[s] = _member_at(inp, s, n, mem, shared, threshold, max_damping, out.q + s * n, out.qdd + s * n,
                                 out.criterion + s, out.damping + s)


cdef void _paper_members_at(const Inputs* inp, double threshold, double max_damping, const Results* out) noexcept nogil:
    """:func:`_members_at` for n = 4, the paper's arm, with its scratch on the stack: every loop of a member
    then has a constant length, which the compiler unrolls, and the scratch is memory no other pointer
    reaches, which it can keep in registers. The same operations in the same order."""
    cdef double work[PAPER_FLOATS]
    cdef Member mem = _member(work, 4)
    _members_at(inp, 4, &mem, threshold, max_damping, out)


if _MEMBER_FLOATS(4) + _solve_work(3, 4) > PAPER_FLOATS:
    raise ImportError(f"_energy: PAPER_FLOATS is below the {_MEMBER_FLOATS(4) + _solve_work(3, 4)} floats of a "
                      "member of 4 joints")


def step(buffer, at, Py_ssize_t batch, h_damping, x_ref, xd_ref, xdd_ref, double half_h, double kd, double kp, weight, w,
         double kappa, double k_n, limit, double threshold, double max_damping, drive=None):
    """``(Q, qdd, criterion, lambda^2, case)`` of one control step of the energy criterion for ``batch``
    members and their ``(B, 3)`` references, each ``(B, n)`` or ``(B,)``, from a state buffer with fields at
    ``at`` (the :class:`~arm4dof.controllers.layout.Offsets` of B members):
    the QP of eqs 64 and 67 with W' = W + kappa M'^-1 (:func:`problem`), solved exactly
    (:func:`solve_qp`), qdd = M'^-1 Q - M'^-1 D (eq 74) and eq 64's value 1/2 Q^T W Q + |p^T Q|.
    ``h_damping`` is h D_implicit ``(n,)``, ``limit`` the barrier's ``(B, n)`` cost (no rows: none).

    With ``drive`` (the tuple of ``Controller.drive_args``), the motor inversion of Q and x_ref - x follow in
    the same call: ``(qdd*, Q_u, voltage, applied, saturated, tip_error)`` of ``_drive.pxd``'s ``drive_step``
    with Q given (qdd* has no rows), appended to the result.
    """
    cdef Inputs inp = _inputs(buffer, at, batch, h_damping, x_ref, xd_ref, xdd_ref, half_h, kd, kp, weight, w, kappa,
                              k_n, limit)
    cdef Py_ssize_t b = inp.b, n = inp.n
    torque, qdd, criterion, damping = empty_f64(2, b, n), empty_f64(2, b, n), empty_f64(1, b), empty_f64(1, b)
    case = _empty_i64(b)
    cdef Results out
    out.q, out.qdd = <double*> cnp.PyArray_DATA(torque), <double*> cnp.PyArray_DATA(qdd)
    out.criterion, out.damping = <double*> cnp.PyArray_DATA(criterion), <double*> cnp.PyArray_DATA(damping)
    out.case = <cnp.int64_t*> cnp.PyArray_DATA(case)
    cdef Member mem
    if n == 4:
        _paper_members_at(&inp, threshold, max_damping, &out)
    else:
        work = empty_f64(1, _MEMBER_FLOATS(n) + _solve_work(3, n))
        mem = _member(<double*> cnp.PyArray_DATA(work), n)
        _members_at(&inp, n, &mem, threshold, max_damping, &out)
    if drive is None:
        return torque, qdd, criterion, damping, case
    return (torque, qdd, criterion, damping, case) + drive_after(drive, inp.buf, at, b, n, NULL, NULL, NULL,
                                                                 inp.x_ref, inp.x_step, torque)


def problem(buffer, at, Py_ssize_t batch, h_damping, x_ref, xd_ref, xdd_ref, double half_h, double kd, double kp, weight, w,
            double kappa, double k_n, limit):
    """``(A, b, W', p, c, M'^-1, M'^-1 D)`` of the step's QP, ``(B, 3, n)``, ``(B, 3)``, ``(B, n, n)``,
    ``(B, n)``, ``(B, n)``, ``(B, n, n)`` and ``(B, n)``: what :func:`step` builds and solves, arguments as there."""
    cdef Inputs inp = _inputs(buffer, at, batch, h_damping, x_ref, xd_ref, xdd_ref, half_h, kd, kp, weight, w, kappa,
                              k_n, limit)
    cdef Py_ssize_t b = inp.b, n = inp.n, s
    a, rhs, wprime, p, c = empty_f64(3, b, 3, n), empty_f64(2, b, 3), empty_f64(3, b, n, n), empty_f64(2, b, n), empty_f64(2, b, n)
    minv, drift, work = empty_f64(3, b, n, n), empty_f64(2, b, n), empty_f64(1, 3 * n * n + 2 * n + 6)
    cdef double* a_ = <double*> cnp.PyArray_DATA(a)
    cdef double* r_ = <double*> cnp.PyArray_DATA(rhs)
    cdef double* w_ = <double*> cnp.PyArray_DATA(wprime)
    cdef double* p_ = <double*> cnp.PyArray_DATA(p)
    cdef double* c_ = <double*> cnp.PyArray_DATA(c)
    cdef double* m_ = <double*> cnp.PyArray_DATA(minv)
    cdef double* d_ = <double*> cnp.PyArray_DATA(drift)
    cdef double* wk = <double*> cnp.PyArray_DATA(work)
    for s in range(b):
        _problem_at(&inp, s, n, wk, a_ + s * 3 * n, r_ + s * 3, m_ + s * n * n, d_ + s * n, p_ + s * n, c_ + s * n)
        _weighted_at(inp.weight, m_ + s * n * n, kappa, n, w_ + s * n * n)
    return a, rhs, wprime, p, c, minv, drift


def solve_qp(a, rhs, weight, p, c, double threshold, double max_damping):
    """``(Q, case, lambda^2, not_spd)`` of min 1/2 Q^T W Q + c^T Q + |p^T Q| s.t. A Q = b for ``(B, m, n)`` A,
    ``(B, m)`` b, one ``(n, n)`` W or ``(B, n, n)`` W, ``(B, n)`` p and c: ``(B, n)``, ``(B,)`` int64 (1: Q+,
    -1: Q-, 0: the kink), ``(B,)`` and ``(B,)`` bool, where W (a member's, or the shared one) is not
    positive definite (its Q is then NaN or meaningless)."""
    cdef const double* ap = f64(a, 3, "a")
    cdef const double* bp = f64(rhs, 2, "rhs")
    cdef bint shared = not (cnp.PyArray_Check(weight) and cnp.PyArray_NDIM(<cnp.ndarray> weight) == 3)
    cdef const double* wp = f64(weight, 2 if shared else 3, "weight")
    cdef const double* pp = f64(p, 2, "p")
    cdef const double* cp = f64(c, 2, "c")
    cdef Py_ssize_t b = dim(a, 0), m = dim(a, 1), n = dim(a, 2), s
    if m < 1 or n < 1:
        raise ValueError(f"a must have at least one row and one column per member, got shape {a.shape}")
    for arr, name in ((rhs, "rhs"), (p, "p"), (c, "c")):
        expect(arr, 0, b, name + " (as a)")
        expect(arr, 1, m if arr is rhs else n, name + " (as a)")
    if not shared:
        expect(weight, 0, b, "weight (as a)")
    expect(weight, 1 - shared, n, "weight (as a)")
    expect(weight, 2 - shared, n, "weight (as a)")
    q, damping, bad, case = empty_f64(2, b, n), empty_f64(1, b), empty_bool(b), _empty_i64(b)
    work = empty_f64(1, n * n + 2 * n * n + n + _solve_work(m, n))
    cdef double* winv = <double*> cnp.PyArray_DATA(work)
    cdef double* wk = winv + n * n
    cdef double* qp = <double*> cnp.PyArray_DATA(q)
    cdef double* dp = <double*> cnp.PyArray_DATA(damping)
    cdef cnp.npy_bool* badp = <cnp.npy_bool*> cnp.PyArray_DATA(bad)
    cdef cnp.int64_t* kp_ = <cnp.int64_t*> cnp.PyArray_DATA(case)
    cdef bint ok = spd_inverse_at(wp, n, wk, winv) if shared else True
    for s in range(b):
        if not shared:
            ok = spd_inverse_at(wp + s * n * n, n, wk, winv)
        badp[s] = not ok
        kp_[s] = _solve_at(ap + s * m * n, bp + s * m, winv, pp + s * n, cp + s * n, m, n, threshold, max_damping,
                           wk + 2 * n * n + n, qp + s * n, dp + s)
    return q, case, damping, bad


def eq64_cost(q, weight, p):
    """Eq 64, 1/2 Q^T W Q + |p^T Q|, ``(B,)`` for ``(B, n)`` Q and p and one ``(n, n)`` W."""
    cdef const double* qp = f64(q, 2, "q")
    cdef const double* wp = f64(weight, 2, "weight")
    cdef const double* pp = f64(p, 2, "p")
    cdef Py_ssize_t b = dim(q, 0), n = dim(q, 1), s
    expect(weight, 0, n, "weight (as q)")
    expect(weight, 1, n, "weight (as q)")
    expect(p, 0, b, "p (as q)")
    expect(p, 1, n, "p (as q)")
    out = empty_f64(1, b)
    cdef double* op = <double*> cnp.PyArray_DATA(out)
    for s in range(b):
        op[s] = _eq64_at(qp + s * n, wp, pp + s * n, n)
    return out
