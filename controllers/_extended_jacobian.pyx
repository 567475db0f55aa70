"""Compiled kernel of :mod:`arm4dof.controllers.extended_jacobian` (Cython, built at install; see setup.py).

One control step of the extended-Jacobian criterion (eqs 13-21) for every batch member, read from the state's
one flat buffer (fields at the :class:`~arm4dof.controllers.layout.Offsets` ``at``):

    J_EXT = [J; df/dq],   qd_r = J_EXT^-1 [xd*; -k_f f (+ the barrier's rows)]                  (eqs 18-19)
    qdd_r = J_EXT^-1 ([xdd* - Jdot qd_r; -k_f (df/dq) qd - (d/dt df/dq) qd_r]),   I = |f|^2 / 2   (eq 21)

J_EXT is factored once per member (LU, partial pivoting) and each solve reuses it. The synergy comes in one of
two ways: df/dq shared by every member with f = (df/dq) q - b computed here (a linear synergy A q - b, whose
(d/dt df/dq) qd_r is exactly 0), or f and df/dq per member with a ``curvature`` callable that gives
(d/dt df/dq) qd_r once qd_r is known (called once per step, between the two solves). A member whose
|det J_EXT| is below ``det_tol`` (or 0) is solved by damped least squares when its lambda^2 is given; without
it the kernel stops before any other work (and before it touches the barrier's shift) and returns which
members are singular, for the caller to raise or to find their lambda^2.
"""

cimport numpy as cnp
import numpy as np
from libc.math cimport fabs
from libc.stdlib cimport free, malloc
from libc.string cimport memcpy, memset

from _drive cimport drive_after
from _arrays cimport dim, empty_bool, empty_f64, expect, f64, f64_out, flags, ref_batch, ref_rows, state_buffer
from _small cimport drift_rhs_at, lu_factor_at, lu_solve_at, task_feedback_at
from _arrays cimport ARM4DOF_SOURCE_SHA256

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


cdef struct Fields:  # the state fields the step reads, each at member 0 of its block in the buffer
    const double* q
    const double* qd
    const double* jac
    const double* jac_dot
    const double* tip
    const double* tip_velocity


cdef struct Factors:  # per-call scratch: each member's J_EXT, the factor its solves use, its xdd*; rows of one
    double* j_ext  # (B, n, n)
    double* lu  # (B, n, n)
    double* xdd  # (B, 3)
    Py_ssize_t* piv  # (B, n)
    Py_ssize_t* gpiv  # (l,) pivots of the barrier's Gram matrix (l = n - 3)
    double* v  # (n,) a right-hand side
    double* x  # (n,) a solution
    double* z  # (n, l) the barrier's Z
    double* gram  # (l, l)
    double* f  # (l,) f(q)
    double* y  # (l,) the barrier's rate


cdef int _fields(object buffer, object at, Py_ssize_t b, Py_ssize_t n, Fields* out) except -1:
    """Point ``out`` at the fields of a state buffer of ``b`` members and ``n`` joints (its length checked)."""
    cdef const double* bp = state_buffer(buffer, at, b, n)
    out.q, out.qd, out.jac, out.jac_dot = bp + <Py_ssize_t> at.q, bp + <Py_ssize_t> at.qd, bp + <Py_ssize_t> at.jac, \
        bp + <Py_ssize_t> at.jac_dot
    out.tip, out.tip_velocity = bp + <Py_ssize_t> at.tip_m, bp + <Py_ssize_t> at.tip_velocity_m_s
    return 0


cdef Py_ssize_t _synergy_stride(object synergy, Py_ssize_t b) except -1:
    """Floats between members' df/dq in a ``(1 or B, l, n)`` array: 0 when one is shared by every member."""
    f64(synergy, 3, "synergy")
    if dim(synergy, 1) < 1 or dim(synergy, 2) != dim(synergy, 1) + 3:
        raise ValueError(f"synergy must be (1 or B, n - 3, n) with n > 3, got shape {synergy.shape}")
    if dim(synergy, 0) != 1:
        expect(synergy, 0, b, "synergy (1 or B members)")
    return 0 if dim(synergy, 0) == 1 else dim(synergy, 1) * dim(synergy, 2)


cdef inline void _extend_at(const double* jac, const double* jf, Py_ssize_t n, double* j_ext) noexcept nogil:
    """J_EXT = [J; df/dq] of one member (eq 18): the 3 task rows, then the n - 3 synergy rows."""
    memcpy(j_ext, jac, 3 * n * sizeof(double))
    memcpy(j_ext + 3 * n, jf, (n - 3) * n * sizeof(double))


cdef inline double _factor_at(const double* j_ext, Py_ssize_t n, double damping, double* lu,
                              Py_ssize_t* piv) noexcept nogil:
    """The factor one member's solves use into ``lu``/``piv``: of J_EXT, or for lambda^2 = ``damping`` > 0 of
    J_EXT J_EXT^T + lambda^2 I. Returns det J_EXT."""
    cdef Py_ssize_t i, j, k
    cdef double acc
    memcpy(lu, j_ext, n * n * sizeof(double))
    cdef double det = lu_factor_at(lu, n, piv)
    if damping > 0.0:
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for k in range(n):
                    acc += j_ext[i * n + k] * j_ext[j * n + k]
                lu[i * n + j] = acc + damping if i == j else acc
        lu_factor_at(lu, n, piv)
    return det


cdef inline void _solve_at(const double* j_ext, const double* lu, const Py_ssize_t* piv, Py_ssize_t n, bint damped,
                           double* v, double* x) noexcept nogil:
    """x with J_EXT x = v (eq 19; ``v`` is overwritten); damped: x = J_EXT^T (J_EXT J_EXT^T + lambda^2 I)^-1 v."""
    cdef Py_ssize_t i, j
    cdef double acc
    lu_solve_at(lu, piv, n, v)
    if not damped:
        memcpy(x, v, n * sizeof(double))
        return
    for j in range(n):
        acc = 0.0
        for i in range(n):
            acc += j_ext[i * n + j] * v[i]
        x[j] = acc


cdef inline void _barrier_at(const double* j_ext, const double* lu, const Py_ssize_t* piv, Py_ssize_t n, bint damped,
                             const double* cost, Factors* fa) noexcept nogil:
    """The barrier's rate y = (Z^T Z)^-1 Z^T c of one member into ``fa.y`` (n - 3), Z = J_EXT^-1 [0; I] (n, n - 3)
    into ``fa.z``: column i moves synergy row i alone and keeps the tip, and Z y is c projected onto Z's span."""
    cdef Py_ssize_t l = n - 3, i, k, r
    cdef double acc
    for i in range(l):
        for k in range(n):
            fa.v[k] = 0.0
        fa.v[3 + i] = 1.0
        _solve_at(j_ext, lu, piv, n, damped, fa.v, fa.x)
        for k in range(n):
            fa.z[k * l + i] = fa.x[k]
    for i in range(l):
        for r in range(l):
            acc = 0.0
            for k in range(n):
                acc += fa.z[k * l + i] * fa.z[k * l + r]
            fa.gram[i * l + r] = acc
        acc = 0.0
        for k in range(n):
            acc += fa.z[k * l + i] * cost[k]
        fa.y[i] = acc
    lu_factor_at(fa.gram, l, fa.gpiv)
    lu_solve_at(fa.gram, fa.gpiv, l, fa.y)


cdef inline Py_ssize_t _factor_all(const Fields* st, const double* jf, Py_ssize_t js, Py_ssize_t b, Py_ssize_t n,
                                   const double* damping, double det_tol, Factors* fa, double* det,
                                   cnp.npy_bool* near) noexcept nogil:
    """J_EXT and its factor for every member, det J_EXT into ``det``; returns how many are singular
    (|det| < ``det_tol`` or det = 0, flagged in ``near``). ``damping`` NULL: every lambda^2 is 0."""
    cdef Py_ssize_t s, count = 0
    for s in range(b):
        _extend_at(st.jac + 3 * n * s, jf + js * s, n, fa.j_ext + n * n * s)
        det[s] = _factor_at(fa.j_ext + n * n * s, n, damping[s] if damping != NULL else 0.0, fa.lu + n * n * s,
                            fa.piv + n * s)
        near[s] = fabs(det[s]) < det_tol or det[s] == 0.0
        count += near[s]
    return count


cdef int _allocate(Factors* fa, Py_ssize_t b, Py_ssize_t n) except -1:
    """Per-call scratch of ``b`` members of ``n`` joints (freed by :func:`_release`)."""
    cdef Py_ssize_t l = n - 3
    fa.j_ext = <double*> malloc((2 * b * n * n + 3 * b + 2 * n + n * l + l * l + 2 * l) * sizeof(double))
    fa.piv = <Py_ssize_t*> malloc((b * n + l) * sizeof(Py_ssize_t))
    if fa.j_ext == NULL or fa.piv == NULL:
        _release(fa)
        raise MemoryError(f"no scratch for {b} members of {n} joints")
    fa.lu = fa.j_ext + b * n * n
    fa.xdd = fa.lu + b * n * n
    fa.v = fa.xdd + 3 * b
    fa.x = fa.v + n
    fa.z = fa.x + n
    fa.gram = fa.z + n * l
    fa.f = fa.gram + l * l
    fa.y = fa.f + l
    fa.gpiv = fa.piv + b * n
    return 0


cdef void _release(Factors* fa) noexcept:
    """Free :func:`_allocate`'s scratch (either pointer may be NULL)."""
    free(fa.j_ext)
    free(fa.piv)
    fa.j_ext, fa.piv = NULL, NULL


cdef inline double _velocity_at(const Fields* st, const double* jf, const double* f_in, const double* offset,
                                const double* x_ref, const double* xd_ref, const double* xdd_ref, const double* cost,
                                double* shift, bint fresh, Py_ssize_t n, bint damped, double h, double kx, double kf,
                                Factors* fa, Py_ssize_t s, double* qd_r) noexcept nogil:
    """Member ``s``'s qd_r (eq 19) into ``qd_r[s]`` and its xdd* into ``fa.xdd[s]``, for its reference rows
    ``x_ref``, ``xd_ref``, ``xdd_ref`` (three floats each); returns I = |f|^2 / 2 (eq 21).

    ``f_in`` NULL: f = (df/dq) q - ``offset``. ``cost`` NULL: no barrier; else its rows -k_f (f - s) - y with
    the shift s (``shift[s]``, set to f first when ``fresh``) advanced by ds/dt = -y over ``h`` [s].
    """
    cdef Py_ssize_t l = n - 3, i, j
    cdef const double* j_ext = fa.j_ext + n * n * s
    cdef const double* lu = fa.lu + n * n * s
    cdef double acc, crit = 0.0
    for i in range(l):
        if f_in != NULL:
            fa.f[i] = f_in[l * s + i]
        else:
            acc = 0.0
            for j in range(n):
                acc += jf[i * n + j] * st.q[n * s + j]
            fa.f[i] = acc - offset[i]
        crit += fa.f[i] * fa.f[i]
    if cost != NULL:
        _barrier_at(j_ext, lu, fa.piv + n * s, n, damped, cost + n * s, fa)
    task_feedback_at(x_ref, xd_ref, xdd_ref, st.tip + 3 * s, st.tip_velocity + 3 * s, 0.5 * h,
                     kx, kx, 0.0, fa.v, fa.xdd + 3 * s)
    for i in range(l):
        fa.v[3 + i] = -kf * fa.f[i]
        if cost != NULL:
            if fresh:
                shift[l * s + i] = fa.f[i]
            shift[l * s + i] = shift[l * s + i] - h * fa.y[i]
            fa.v[3 + i] = fa.v[3 + i] + kf * shift[l * s + i] - fa.y[i]
    _solve_at(j_ext, lu, fa.piv + n * s, n, damped, fa.v, qd_r + n * s)
    return 0.5 * crit


cdef inline void _acceleration_at(const Fields* st, const double* jf, const double* curvature, Py_ssize_t n,
                                  bint damped, double kf, Factors* fa, Py_ssize_t s, const double* qd_r,
                                  double* qdd_r) noexcept nogil:
    """Member ``s``'s qdd_r (d/dt of eq 18) into ``qdd_r[s]``: J_EXT^-1 [xdd* - Jdot qd_r; -k_f (df/dq) qd - c],
    c = (d/dt df/dq) qd_r from ``curvature[s]`` (NULL: 0, a linear synergy)."""
    cdef Py_ssize_t l = n - 3, i, j
    cdef double acc
    drift_rhs_at(fa.xdd + 3 * s, st.jac_dot + 3 * n * s, qd_r + n * s, n, fa.v)
    for i in range(l):
        acc = 0.0
        for j in range(n):
            acc += jf[i * n + j] * st.qd[n * s + j]
        fa.v[3 + i] = -kf * acc if curvature == NULL else -kf * acc - curvature[l * s + i]
    _solve_at(fa.j_ext + n * n * s, fa.lu + n * n * s, fa.piv + n * s, n, damped, fa.v, qdd_r + n * s)


cdef const double* _damping_of(object damping, Py_ssize_t b) except? NULL:
    """The lambda^2 of every member, ``(B,)``, or NULL for ``(0,)`` (not known yet: a singular member stops)."""
    cdef const double* dp = f64(damping, 1, "damping")
    if dim(damping, 0) == 0:
        return NULL
    expect(damping, 0, b, "damping")
    return dp


cdef object _copy_damping(const double* dp, Py_ssize_t b):
    """lambda^2 per member as a new ``(B,)`` array: the given ones, or 0."""
    out = empty_f64(1, b)
    cdef double* op = <double*> cnp.PyArray_DATA(out)
    cdef Py_ssize_t s
    for s in range(b):
        op[s] = dp[s] if dp != NULL else 0.0
    return out


cdef struct Inputs:  # the step's arrays other than the state, checked (NULL: not given)
    const double* x_ref
    const double* xd_ref
    const double* xdd_ref
    Py_ssize_t x_step  # member s's reference rows at s times these (ref_rows)
    Py_ssize_t xd_step
    Py_ssize_t xdd_step
    const double* jf  # df/dq of member 0
    Py_ssize_t js  # floats between members' df/dq (0: shared)
    const double* f  # NULL: f = (df/dq) q - offset
    const double* offset
    const double* damping
    const double* cost
    double* shift


cdef int _inputs(object x_ref, object xd_ref, object xdd_ref, object synergy, object f, object offset,
                 object damping, object cost, object shift, Inputs* out) except -1:
    """Check :func:`resolve`'s arrays against B = len(x_ref) and n = synergy.shape[2], and point ``out`` at them."""
    cdef Py_ssize_t b = ref_batch(x_ref)
    out.x_ref = ref_rows(x_ref, b, "x_ref", &out.x_step)
    out.xd_ref = ref_rows(xd_ref, b, "xd_ref", &out.xd_step)
    out.xdd_ref = ref_rows(xdd_ref, b, "xdd_ref", &out.xdd_step)
    out.js = _synergy_stride(synergy, b)
    cdef Py_ssize_t n = dim(synergy, 2), l = dim(synergy, 1)
    out.jf, out.f, out.offset = f64(synergy, 3, "synergy"), f64(f, 2, "f"), f64(offset, 1, "offset")
    expect(f, 1, l, "f")
    if dim(f, 0) > 0:
        expect(f, 0, b, "f")
    else:
        out.f = NULL
        expect(offset, 0, l, "offset")
    out.damping, out.cost, out.shift = _damping_of(damping, b), f64(cost, 2, "cost"), NULL
    if dim(cost, 0) == 0:
        out.cost = NULL
        return 0
    expect(cost, 0, b, "cost")
    expect(cost, 1, n, "cost")
    out.shift = f64_out(shift, 2, "shift")
    expect(shift, 0, b, "shift")
    expect(shift, 1, l, "shift")
    return 0


cdef inline void _velocities_at(const Fields* st, const Inputs* a, bint fresh, const cnp.npy_bool* fresh_rows,
                                Py_ssize_t b, Py_ssize_t n, double h, double kx, double kf, Factors* fa, double* qd_r,
                                double* criterion) noexcept nogil:
    """Every member's :func:`_velocity_at` in turn (``n`` joints): qd_r into ``qd_r``, I into ``criterion``; the
    shift starts at f for every member when ``fresh``, else for those ``fresh_rows`` flags (NULL: none)."""
    cdef Py_ssize_t s
    for s in range(b):
        criterion[s] = _velocity_at(st, a.jf + a.js * s, a.f, a.offset, a.x_ref + a.x_step * s,
                                    a.xd_ref + a.xd_step * s, a.xdd_ref + a.xdd_step * s, a.cost, a.shift,
                                    fresh or (fresh_rows != NULL and fresh_rows[s]), n,
                                    a.damping != NULL and a.damping[s] > 0.0, h, kx, kf, fa, s, qd_r)


cdef inline void _accelerations_at(const Fields* st, const Inputs* a, const double* curvature, Py_ssize_t b,
                                   Py_ssize_t n, double kf, Factors* fa, const double* qd_r,
                                   double* qdd_r) noexcept nogil:
    """Every member's :func:`_acceleration_at` in turn (``n`` joints) into ``qdd_r``."""
    cdef Py_ssize_t s
    for s in range(b):
        _acceleration_at(st, a.jf + a.js * s, curvature, n, a.damping != NULL and a.damping[s] > 0.0, kf, fa, s, qd_r,
                         qdd_r)


def resolve(buffer, at, x_ref, xd_ref, xdd_ref, synergy, f, offset, curvature, damping, cost, shift, fresh,
            double h, double kx, double kf, double det_tol, drive=None):
    """One step of every member: ``(qd_r, qdd_r, criterion, damping, det)``, ``(B, n)``, ``(B, n)``, ``(B,)`` x 3.

    Args: the state ``buffer`` and its ``at`` offsets; the reference ``(B, 3)`` x_ref, xd_ref, xdd_ref;
    ``synergy`` df/dq ``(1, l, n)`` shared or ``(B, l, n)``; ``f`` ``(B, l)``, or ``(0, l)`` for
    f = (df/dq) q - ``offset`` ``(l,)``; ``curvature`` None (a linear synergy) or a callable qd_r ``(B, n)``
    -> (d/dt df/dq) qd_r ``(B, l)``; ``damping`` lambda^2 ``(B,)`` (> 0: damped least squares there) or
    ``(0,)``; the barrier's ``cost`` c ``(B, n)`` and its ``shift`` s ``(B, l)``, written in place (set to f
    first if ``fresh`` is True, or for the members a ``(B,)`` bool array ``fresh`` flags), or ``cost`` ``(0, 0)``
    for none; the timestep ``h`` [s], gains ``kx``, ``kf`` [1/s].

    If a member is singular (|det J_EXT| < ``det_tol`` or 0) and ``damping`` is ``(0,)``, nothing else is done
    and the result is ``(None, None, None, near, det)``, ``near`` the ``(B,)`` flags.

    With ``drive`` (the tuple of ``Controller.drive_args``), the end of the step follows in the same call:
    ``(qdd*, Q_u, voltage, applied, saturated, tip_error)`` of ``_drive.pxd``'s ``drive_step`` for the joint
    reference (q, qd_r, qdd_r), appended to the result (not to the singular members' early one).
    """
    cdef Inputs a
    memset(&a, 0, sizeof(Inputs))
    _inputs(x_ref, xd_ref, xdd_ref, synergy, f, offset, damping, cost, shift, &a)
    cdef Py_ssize_t b = ref_batch(x_ref), n = dim(synergy, 2), singular
    cdef const cnp.npy_bool* fresh_rows = NULL
    cdef bint fresh_all = False
    if isinstance(fresh, (bool, np.bool_)):
        fresh_all = fresh
    else:
        fresh_rows = flags(fresh, 1, "fresh")
        expect(fresh, 0, b, "fresh")
    cdef Fields st
    _fields(buffer, at, b, n, &st)
    det, near = empty_f64(1, b), empty_bool(b)
    qd_r, qdd_r, criterion = empty_f64(2, b, n), empty_f64(2, b, n), empty_f64(1, b)
    cdef double* qp = <double*> cnp.PyArray_DATA(qd_r)
    cdef double* ap = <double*> cnp.PyArray_DATA(qdd_r)
    cdef double* ip = <double*> cnp.PyArray_DATA(criterion)
    cdef const double* cv
    cdef Factors fa
    _allocate(&fa, b, n)
    cdef double* dp = <double*> cnp.PyArray_DATA(det)
    cdef cnp.npy_bool* np_ = <cnp.npy_bool*> cnp.PyArray_DATA(near)
    cdef bint paper = n == 4  # the paper's arm: every loop of a member at a constant length, which the compiler unrolls
    try:
        singular = (_factor_all(&st, a.jf, a.js, b, 4, a.damping, det_tol, &fa, dp, np_) if paper
                    else _factor_all(&st, a.jf, a.js, b, n, a.damping, det_tol, &fa, dp, np_))
        if singular and a.damping == NULL:
            return None, None, None, near, det
        if paper:
            _velocities_at(&st, &a, fresh_all, fresh_rows, b, 4, h, kx, kf, &fa, qp, ip)
        else:
            _velocities_at(&st, &a, fresh_all, fresh_rows, b, n, h, kx, kf, &fa, qp, ip)
        cv = NULL
        if curvature is not None:  # (d/dt df/dq) qd_r of a callable synergy, now that qd_r is known
            bend = curvature(qd_r)
            cv = f64(bend, 2, "curvature(qd_r)")
            expect(bend, 0, b, "curvature(qd_r)")
            expect(bend, 1, n - 3, "curvature(qd_r)")
        if paper:
            _accelerations_at(&st, &a, cv, b, 4, kf, &fa, qp, ap)
        else:
            _accelerations_at(&st, &a, cv, b, n, kf, &fa, qp, ap)
    finally:
        _release(&fa)
    if drive is None:
        return qd_r, qdd_r, criterion, _copy_damping(a.damping, b), det
    return (qd_r, qdd_r, criterion, _copy_damping(a.damping, b), det) + drive_after(
        drive, f64(buffer, 1, "buffer"), at, b, n, ap, qp, st.q, a.x_ref, a.x_step)  # the buffer _fields checked


def solve(buffer, at, synergy, damping, rhs, double det_tol):
    """``(x, near, det)``: x ``(B, n)`` with J_EXT x = ``rhs`` ``(B, n)`` (eq 19; damped least squares where
    ``damping`` lambda^2 ``(B,)`` is > 0), or None when a member is singular and ``damping`` is ``(0,)``;
    ``near`` and ``det`` as for :func:`resolve`."""
    cdef const double* rp = f64(rhs, 2, "rhs")
    cdef Py_ssize_t b = dim(rhs, 0), js = _synergy_stride(synergy, b), n = dim(synergy, 2), s
    expect(rhs, 1, n, "rhs")
    cdef const double* dp = _damping_of(damping, b)
    cdef Fields st
    _fields(buffer, at, b, n, &st)
    det, near, x = empty_f64(1, b), empty_bool(b), empty_f64(2, b, n)
    cdef Factors fa
    _allocate(&fa, b, n)
    try:
        if _factor_all(&st, f64(synergy, 3, "synergy"), js, b, n, dp, det_tol, &fa, <double*> cnp.PyArray_DATA(det),
                       <cnp.npy_bool*> cnp.PyArray_DATA(near)) and dp == NULL:
            return None, near, det
        for s in range(b):
            memcpy(fa.v, rp + n * s, n * sizeof(double))
            _solve_at(fa.j_ext + n * n * s, fa.lu + n * n * s, fa.piv + n * s, n, dp != NULL and dp[s] > 0.0, fa.v,
                      <double*> cnp.PyArray_DATA(x) + n * s)
    finally:
        _release(&fa)
    return x, near, det


def extended(buffer, at, synergy, Py_ssize_t b):
    """J_EXT = [J; df/dq] (eq 18) of ``b`` members, ``(B, n, n)``."""
    cdef Py_ssize_t js = _synergy_stride(synergy, b), n = dim(synergy, 2), s
    cdef const double* jf = f64(synergy, 3, "synergy")
    cdef Fields st
    _fields(buffer, at, b, n, &st)
    out = empty_f64(3, b, n, n)
    for s in range(b):
        _extend_at(st.jac + 3 * n * s, jf + js * s, n, <double*> cnp.PyArray_DATA(out) + n * n * s)
    return out
