"""Compiled kernels of :mod:`arm4dof.envs.core.metrics` (Cython, built at install; see setup.py).

Each kernel loops over the simulations s of C-ordered arrays with a leading batch axis B and updates
the sink's accumulators in place; every sum runs over the motors in order, so a simulation's metrics
do not depend on the size of its batch.
"""

cimport numpy as cnp
from libc.math cimport fabs

from _arrays cimport dim, expect, f64, f64_out, flags, flags_out, i64, i64_out, motors_of, ref_rows, rows, state_buffer
from _arrays cimport ARM4DOF_SOURCE_SHA256, py_max, py_min

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


cdef inline double _applied(double current_a, double limit_a) noexcept nogil:
    """The current one motor applies [A]: its winding current clipped to +-i_max (NaN stays NaN), as
    ``Robot.applied_currents`` gives it outside the kernels."""
    return py_min(py_max(current_a, -limit_a), limit_a)


cdef inline double _tip_error_sq(const double* x_ref, const double* tip) noexcept nogil:
    """``|x_ref - x|^2`` of one sample [m^2], summed over x, y, z in order."""
    cdef double dx = x_ref[0] - tip[0], dy = x_ref[1] - tip[1], dz = x_ref[2] - tip[2]
    return dx * dx + dy * dy + dz * dz


cdef inline double _sample_currents(const double* current, const double* i_max, const double* u_prev, double* peak_i,
                                    Py_ssize_t n, double past_limit, bint* beyond) noexcept nogil:
    """One simulation's power ``u(k-1) . i(k)`` [W] with i the applied currents; ``peak_i`` takes their
    magnitudes; ``beyond``: whether a winding current lay past its limit by more than ``past_limit``."""
    cdef double power = 0.0, i
    cdef bint past = False
    cdef Py_ssize_t a
    for a in range(n):
        i = _applied(current[a], i_max[a])
        past = past | (fabs(current[a]) > i_max[a] * (1.0 + past_limit))
        peak_i[a] = py_max(peak_i[a], fabs(i))
        power += u_prev[a] * i
    beyond[0] = past
    return power


cdef inline bint _step_commands(const double* torque, const double* voltage, const cnp.npy_bool* saturated,
                                double* peak_tau, double* peak_u, Py_ssize_t n) noexcept nogil:
    """``peak_tau`` and ``peak_u`` take one simulation's command; whether any motor saturated in it."""
    cdef bint any_saturated = False
    cdef Py_ssize_t a
    for a in range(n):
        peak_tau[a] = py_max(peak_tau[a], fabs(torque[a]))
        peak_u[a] = py_max(peak_u[a], fabs(voltage[a]))
        any_saturated = any_saturated | saturated[a]
    return any_saturated


cdef struct Samples:
    # one sample of every simulation: row s of each field at ``field + s * field_step``
    const double* x_ref
    const double* tip
    const double* current
    const double* q
    const double* torque
    const double* voltage
    const cnp.npy_bool* saturated
    Py_ssize_t x_step, tip_step, current_step, q_step, torque_step, voltage_step, saturated_step
    Py_ssize_t n_current, n_torque, n_q


cdef void _accumulate(Samples* x, Py_ssize_t b, const cnp.int64_t* kp, const cnp.int64_t* kkp, const double* ip,
                      const double* upp, Py_ssize_t u_step, const cnp.npy_bool* divp, double* maxp, double* sump,
                      double* powp, double* ptp, double* pup, double* pip, Py_ssize_t peak_step, cnp.int64_t* ssp,
                      double* qfp, Py_ssize_t qf_step, cnp.npy_bool* dirp, cnp.npy_bool* fpp,
                      double past_limit) noexcept nogil:
    """Sample k of each simulation still inside its run (see :func:`accumulate`)."""
    cdef Py_ssize_t s, d
    cdef double sq, power
    cdef bint beyond, any_saturated
    cdef cnp.int64_t ks, kk
    for s in range(b):
        ks, kk = kp[s], kkp[s]
        if ks > kk or dirp[s]:
            continue
        if divp[s]:
            dirp[s] = True
            continue
        sq = _tip_error_sq(x.x_ref + s * x.x_step, x.tip + s * x.tip_step)
        maxp[s] = py_max(maxp[s], sq)
        sump[s] += sq
        power = _sample_currents(x.current + s * x.current_step, ip, upp + s * u_step, pip + s * peak_step,
                                 x.n_current, past_limit, &beyond)
        if ks >= 1:  # step k-1 ended here: its energy, and its saturation unless the policy's flag counted it
            powp[s] += power
            ssp[s] += beyond and not fpp[s]
        if ks < kk:
            any_saturated = _step_commands(x.torque + s * x.torque_step, x.voltage + s * x.voltage_step,
                                           x.saturated + s * x.saturated_step, ptp + s * peak_step,
                                           pup + s * peak_step, x.n_torque)
            ssp[s] += any_saturated
            fpp[s] = any_saturated
        else:
            for d in range(x.n_q):
                qfp[s * qf_step + d] = x.q[s * x.q_step + d]


cdef _add(Samples* x, k, n_steps, i_max, u_prev, diverged, max_sq, sum_sq, power_sum, peak_tau, peak_u, peak_i,
          saturated_steps, q_final, diverged_in_run, flagged_prev, double past_limit):
    """Check the sink's own arrays and run :func:`_accumulate` on ``x``."""
    cdef const cnp.int64_t* kp = i64(k, 1, "k")
    cdef const cnp.int64_t* kkp = i64(n_steps, 1, "n_steps")
    cdef const double* ip = f64(i_max, 1, "i_max")
    cdef const double* upp = f64(u_prev, 2, "u_prev")
    cdef const cnp.npy_bool* divp = flags(diverged, 1, "diverged")
    cdef double* maxp = f64_out(max_sq, 1, "max_sq")
    cdef double* sump = f64_out(sum_sq, 1, "sum_sq")
    cdef double* powp = f64_out(power_sum, 1, "power_sum")
    cdef double* ptp = f64_out(peak_tau, 2, "peak_tau")
    cdef double* pup = f64_out(peak_u, 2, "peak_u")
    cdef double* pip = f64_out(peak_i, 2, "peak_i")
    cdef cnp.int64_t* ssp = i64_out(saturated_steps, 1, "saturated_steps")
    cdef double* qfp = f64_out(q_final, 2, "q_final")
    cdef cnp.npy_bool* dirp = flags_out(diverged_in_run, 1, "diverged_in_run")
    cdef cnp.npy_bool* fpp = flags_out(flagged_prev, 1, "flagged_prev")
    cdef Py_ssize_t b = dim(n_steps, 0), n_act = x.n_current
    for name, arr in (("k", k), ("diverged", diverged), ("max_sq", max_sq), ("sum_sq", sum_sq),
                      ("power_sum", power_sum), ("saturated_steps", saturated_steps),
                      ("diverged_in_run", diverged_in_run), ("flagged_prev", flagged_prev)):
        expect(arr, 0, b, name)
    for name, arr in (("u_prev", u_prev), ("peak_tau", peak_tau), ("peak_u", peak_u), ("peak_i", peak_i)):
        expect(arr, 0, b, name)
        expect(arr, 1, n_act, name)
    expect(i_max, 0, n_act, "i_max")
    expect(q_final, 0, b, "q_final")
    expect(q_final, 1, x.n_q, "q_final")
    _accumulate(x, b, kp, kkp, ip, upp, dim(u_prev, 1), divp, maxp, sump, powp, ptp, pup, pip,
                dim(peak_tau, 1), ssp, qfp, dim(q_final, 1), dirp, fpp, past_limit)


def accumulate(k, n_steps, x_ref, tip, current, i_max, q, torque, voltage, saturated, u_prev, diverged, max_sq,
               sum_sq, power_sum, peak_tau, peak_u, peak_i, saturated_steps, q_final, diverged_in_run, flagged_prev,
               double past_limit):
    """Add sample k of each simulation still inside its run (in place; see :mod:`arm4dof.envs.core.metrics`).

    ``k``, ``n_steps`` and ``saturated_steps`` ``(B,)`` int64; ``diverged``, ``diverged_in_run`` and
    ``flagged_prev`` ``(B,)`` bool; ``saturated`` ``(B, n)`` bool; the rest float64, ``(B, 3)`` positions,
    ``(B, n)`` per motor or joint, ``(n,)`` ``i_max`` and ``(B,)`` sums.
    """
    cdef Samples x
    cdef Py_ssize_t b = dim(n_steps, 0)
    x.x_ref = ref_rows(x_ref, b, "x_ref", &x.x_step)
    x.tip, x.tip_step = rows(tip, b, 3, "tip"), 3
    x.current, x.current_step, x.n_current = f64(current, 2, "current"), dim(current, 1), dim(current, 1)
    x.q, x.q_step, x.n_q = f64(q, 2, "q"), dim(q, 1), dim(q, 1)
    expect(current, 0, b, "current")
    expect(q, 0, b, "q")
    _commands(&x, torque, voltage, saturated, b)
    _add(&x, k, n_steps, i_max, u_prev, diverged, max_sq, sum_sq, power_sum, peak_tau, peak_u, peak_i,
         saturated_steps, q_final, diverged_in_run, flagged_prev, past_limit)


def accumulate_state(k, n_steps, x_ref, buffer, at, torque, voltage, saturated, i_max, u_prev, diverged, max_sq,
                     sum_sq, power_sum, peak_tau, peak_u, peak_i, saturated_steps, q_final, diverged_in_run,
                     flagged_prev, double past_limit):
    """:func:`accumulate` with the tip, the winding currents and q read from a state buffer (fields at the
    ``Offsets`` ``at``, controllers/layout.py) instead of arrays of their own."""
    cdef Py_ssize_t b = dim(n_steps, 0), n = dim(q_final, 1)
    cdef const double* bp = state_buffer(buffer, at, b, n)
    cdef Py_ssize_t n_act = motors_of(at, b)
    cdef Samples x
    x.x_ref = ref_rows(x_ref, b, "x_ref", &x.x_step)
    x.tip, x.tip_step = bp + <Py_ssize_t> at.tip_m, 3
    x.current, x.current_step, x.n_current = bp + <Py_ssize_t> at.current_a, n_act, n_act
    x.q, x.q_step, x.n_q = bp + <Py_ssize_t> at.q, n, n
    _commands(&x, torque, voltage, saturated, b)
    _add(&x, k, n_steps, i_max, u_prev, diverged, max_sq, sum_sq, power_sum, peak_tau, peak_u, peak_i,
         saturated_steps, q_final, diverged_in_run, flagged_prev, past_limit)


cdef int _commands(Samples* x, torque, voltage, saturated, Py_ssize_t b) except -1:
    """The command fields of ``x``: the torque, the voltages and the saturation flags of one step, ``(b, n)`` each
    with n the motors of the currents already in ``x``."""
    x.torque, x.torque_step, x.n_torque = f64(torque, 2, "torque"), dim(torque, 1), dim(torque, 1)
    x.voltage, x.voltage_step = f64(voltage, 2, "voltage"), dim(voltage, 1)
    x.saturated, x.saturated_step = flags(saturated, 2, "saturated"), dim(saturated, 1)
    for name, arr in (("torque", torque), ("voltage", voltage), ("saturated", saturated)):
        expect(arr, 0, b, name)
        expect(arr, 1, x.n_current, name)
    return 0


def add_energy(energy, double h, voltage, buffer, cnp.int64_t current_at, i_max):
    """``energy[s] += h sum_a u[s, a] i[s, a]`` (in place), i the winding currents read from the state's
    ``buffer`` at ``current_at + s n + a`` (n the motors of ``voltage``) clipped to ``i_max`` [J]."""
    cdef double* ep = f64_out(energy, 1, "energy")
    cdef const double* up = f64(voltage, 2, "voltage")
    cdef const double* bp = f64(buffer, 1, "buffer")
    cdef const double* ip = f64(i_max, 1, "i_max")
    cdef Py_ssize_t b = dim(energy, 0), n = dim(voltage, 1), s, a
    cdef double power
    for s in range(b):
        power = 0.0  # [W]
        for a in range(n):
            power += up[s * n + a] * _applied(bp[current_at + s * n + a], ip[a])
        ep[s] += h * power
