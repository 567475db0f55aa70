"""Compiled kernel of :mod:`arm4dof.envs.core.energy` (Cython, built at install; see setup.py).

It loops over the simulations s of C-ordered arrays with a leading batch axis B and updates the
balance's sums in place; every sum runs over the joints and motors in order, so a simulation's
terms do not depend on the size of its batch.
"""

cimport numpy as cnp

from _arrays cimport dim, f64, f64_out, flags, i64, motors_of, state_buffer
from _arrays cimport ARM4DOF_SOURCE_SHA256

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


cdef inline double _kinetic(const double* mass, Py_ssize_t row, const double* qd, Py_ssize_t n) noexcept nogil:
    """``1/2 qd^T M qd`` of one simulation [J] (eq 41), ``M`` its mass matrix (rows ``row`` apart), row by row."""
    cdef double ke = 0.0, acc
    cdef Py_ssize_t i, j
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += mass[i * row + j] * qd[j]
        ke += 0.5 * qd[i] * acc
    return ke


cdef inline double _inductive(const double* inductance, const double* current_w, Py_ssize_t n) noexcept nogil:
    """``sum_a 1/2 L_a i_w,a^2`` of one simulation [J]."""
    cdef double ind = 0.0
    cdef Py_ssize_t a
    for a in range(n):
        ind += 0.5 * inductance[a] * (current_w[a] * current_w[a])
    return ind


cdef inline double _applied(double current_a, double limit_a) noexcept nogil:
    """The winding current clipped to +-i_max [A], as Python's ``min(max(i, -i_max), i_max)`` (NaN stays NaN)."""
    cdef double i = -limit_a if -limit_a > current_a else current_a
    return limit_a if limit_a < i else i


cdef inline double _add_copper(double acc, const double* resistance, const double* current_w, const double* i_max,
                               Py_ssize_t n) noexcept nogil:
    """``acc + R_a i_a^2`` added motor by motor [W], i_a the applied current."""
    cdef double i
    cdef Py_ssize_t a
    for a in range(n):
        i = _applied(current_w[a], i_max[a])
        acc += resistance[a] * i * i
    return acc


cdef struct Fields:
    # one sample of every simulation: row s of each field at ``field + s * field_step``
    const double* current_w
    const double* q
    const double* qd
    const double* mass
    Py_ssize_t current_step, q_step, qd_step, mass_step, mass_row, na, nq, nv


cdef int _accumulate(Fields* x, k, n_steps, diverged, i_max, resistance, inductance, damping, copper, friction,
                     ke_start, ke_end, ind_start, ind_end, q_start) except -1:
    """Sample k of each simulation inside its run and not diverged (see :func:`accumulate`)."""
    cdef const cnp.int64_t* kp = i64(k, 1, "k")
    cdef const cnp.int64_t* kkp = i64(n_steps, 1, "n_steps")
    cdef const cnp.npy_bool* divp = flags(diverged, 1, "diverged")
    cdef const double* ip = f64(i_max, 1, "i_max")
    cdef const double* rp = f64(resistance, 1, "resistance")
    cdef const double* lp = f64(inductance, 1, "inductance")
    cdef const double* dp = f64(damping, 1, "damping")
    cdef double* cop = f64_out(copper, 1, "copper")
    cdef double* frp = f64_out(friction, 1, "friction")
    cdef double* ke0 = f64_out(ke_start, 1, "ke_start")
    cdef double* ke1 = f64_out(ke_end, 1, "ke_end")
    cdef double* ind0 = f64_out(ind_start, 1, "ind_start")
    cdef double* ind1 = f64_out(ind_end, 1, "ind_end")
    cdef double* q0 = f64_out(q_start, 2, "q_start")
    cdef Py_ssize_t b = dim(n_steps, 0), q0_step = dim(q_start, 1), s, d
    cdef double ke, ind, v
    cdef const double* cw
    cdef const double* qd
    cdef cnp.int64_t ks
    for s in range(b):
        ks = kp[s]
        if ks > kkp[s] or divp[s]:
            continue
        cw, qd = x.current_w + s * x.current_step, x.qd + s * x.qd_step
        ke = _kinetic(x.mass + s * x.mass_step, x.mass_row, qd, x.nv)
        ind = _inductive(lp, cw, x.na)
        if ks == 0:
            ke0[s], ind0[s] = ke, ind
            for d in range(x.nq):
                q0[s * q0_step + d] = x.q[s * x.q_step + d]
        if ks == kkp[s]:
            ke1[s], ind1[s] = ke, ind
        if ks >= 1:
            cop[s] = _add_copper(cop[s], rp, cw, ip, x.na)
            for d in range(x.nv):
                v = qd[d]
                frp[s] += dp[d] * (v * v)
    return 0


def accumulate(k, n_steps, diverged, current_w, i_max, q, qd, mass, resistance, inductance, damping, copper,
               friction, ke_start, ke_end, ind_start, ind_end, q_start):
    """Add sample k of each simulation inside its run and not diverged (in place; see
    :mod:`arm4dof.envs.core.energy`): the copper and friction sums from k = 1, the kinetic and inductive
    energies and q at k = 0 and k = K.

    ``k``, ``n_steps`` ``(B,)`` int64, ``diverged`` ``(B,)`` bool, ``mass`` ``(B, n, n)``, the other
    arrays float64, ``(B, n)`` per joint or motor, ``(n,)`` per motor or joint constants, ``(B,)`` sums.
    """
    cdef Fields x
    x.current_w, x.current_step, x.na = f64(current_w, 2, "current_w"), dim(current_w, 1), dim(current_w, 1)
    x.q, x.q_step, x.nq = f64(q, 2, "q"), dim(q, 1), dim(q, 1)
    x.qd, x.qd_step, x.nv = f64(qd, 2, "qd"), dim(qd, 1), dim(qd, 1)
    x.mass, x.mass_step, x.mass_row = f64(mass, 3, "mass"), dim(mass, 1) * dim(mass, 2), dim(mass, 2)
    _accumulate(&x, k, n_steps, diverged, i_max, resistance, inductance, damping, copper, friction, ke_start,
                ke_end, ind_start, ind_end, q_start)


def accumulate_state(k, n_steps, diverged, buffer, at, i_max, resistance, inductance, damping, copper, friction,
                     ke_start, ke_end, ind_start, ind_end, q_start):
    """:func:`accumulate` with the winding currents, q, qd and M read from a state buffer (fields at the
    ``Offsets`` ``at``, controllers/layout.py) instead of arrays of their own."""
    cdef Py_ssize_t b = dim(n_steps, 0), n = dim(q_start, 1)
    cdef const double* bp = state_buffer(buffer, at, b, n)
    cdef Py_ssize_t n_act = motors_of(at, b)
    cdef Fields x
    x.current_w, x.current_step, x.na = bp + <Py_ssize_t> at.current_a, n_act, n_act
    x.q, x.q_step, x.nq = bp + <Py_ssize_t> at.q, n, n
    x.qd, x.qd_step, x.nv = bp + <Py_ssize_t> at.qd, n, n
    x.mass, x.mass_step, x.mass_row = bp + <Py_ssize_t> at.mass, n * n, n
    _accumulate(&x, k, n_steps, diverged, i_max, resistance, inductance, damping, copper, friction, ke_start,
                ke_end, ind_start, ind_end, q_start)
