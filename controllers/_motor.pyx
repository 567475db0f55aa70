"""Compiled kernels of :mod:`arm4dof.controllers.motor` (Cython, built at install; see setup.py).

Eq 53's torque and the motor inversion (eqs 9-11) read the state through its one flat buffer, at the
offsets of :class:`~arm4dof.controllers.layout.Offsets`; the motors' constants are the
:data:`~arm4dof.controllers.robot.MotorConstants` records, read through a C struct of the same layout.
Every batch member is computed on its own, in the same order whatever B.
"""

cimport numpy as cnp

from _arrays cimport dim, empty_bool, empty_f64, expect, f64, f64_out, i64
from _arrays cimport ARM4DOF_SOURCE_SHA256

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


ctypedef packed struct Motor:
    # One MotorConstants record: nine float64 fields, in the dtype's order.
    double torque_limit_nm
    double volts_per_nm
    double carry_ohm
    double emf_v_per_rad_s
    double amps_per_volt
    double current_kept
    double nm_per_amp
    double voltage_low_v
    double voltage_high_v


#: The field names of :c:type:`Motor`, in order (each a float64 at 8 bytes times its index).
_MOTOR_FIELDS = ("torque_limit_nm", "volts_per_nm", "carry_ohm", "emf_v_per_rad_s", "amps_per_volt",
                 "current_kept", "nm_per_amp", "voltage_low_v", "voltage_high_v")
cdef object _motor_dtype = None  # the last dtype found to match Motor


cdef inline const Motor* _motors(object motors) except NULL:
    """The records of a C-contiguous 1-D array whose dtype is laid out as :c:type:`Motor`."""
    global _motor_dtype
    if not cnp.PyArray_Check(motors) or cnp.PyArray_NDIM(<cnp.ndarray> motors) != 1 \
            or not cnp.PyArray_IS_C_CONTIGUOUS(<cnp.ndarray> motors):
        raise TypeError(f"motors must be a C-contiguous 1-D MotorConstants array, got {motors!r}")
    dt = motors.dtype
    if dt is not _motor_dtype:
        f8 = cnp.PyArray_DescrFromType(cnp.NPY_FLOAT64)
        if (dt.itemsize != sizeof(Motor) or dt.names != _MOTOR_FIELDS
                or any(dt.fields[name][0] != f8 or dt.fields[name][1] != 8 * k
                       for k, name in enumerate(_MOTOR_FIELDS))):
            raise TypeError(f"motors must have the MotorConstants dtype {_MOTOR_FIELDS} of float64, got {dt}")
        _motor_dtype = dt
    return <const Motor*> cnp.PyArray_DATA(<cnp.ndarray> motors)


cdef inline double _clip(double x, double low, double high) noexcept nogil:
    """``min(max(x, low), high)`` with Python's comparisons (a NaN ``x`` stays NaN)."""
    if low > x:
        x = low
    if high < x:
        x = high
    return x


cdef inline bint _apply(double u, double qd, double current, const Motor* m, double* u_clip,
                        double* applied) noexcept nogil:
    """One motor's step for voltage ``u`` at joint speed ``qd`` and current ``i``: the clipped voltage
    into ``u_clip``, the joint torque it applies into ``applied``; true if either was clipped.

        u' = clip(u, ctrlrange),   i+ = E/R (u' - K N qd) + (1 - E) i,   tau = clip(N K i+, +-N K i_max)
    """
    cdef double limit = m.torque_limit_nm
    cdef double emf = m.emf_v_per_rad_s * qd  # back-EMF K N qd (eq 11)
    u_clip[0] = _clip(u, m.voltage_low_v, m.voltage_high_v)
    cdef double i_next = (u_clip[0] - emf) * m.amps_per_volt + m.current_kept * current
    cdef double tau = m.nm_per_amp * i_next
    applied[0] = _clip(tau, -limit, limit)
    return u_clip[0] != u or applied[0] != tau


cdef inline void _eq53(const double* buffer, Py_ssize_t q_at, Py_ssize_t qd_at, Py_ssize_t mass_at,
                       Py_ssize_t bias_at, Py_ssize_t passive_at, const double* h_damping,
                       const double* qdd_r, const double* qd_r, const double* q_r, Py_ssize_t nr, Py_ssize_t nd,
                       Py_ssize_t nq, double kv, double kq, double* qdd, double* torque, Py_ssize_t nv,
                       Py_ssize_t s) noexcept nogil:
    """Batch member ``s`` of eq 53: qdd* into ``qdd[s]`` and Q_u into ``torque[s]`` (both ``nv`` wide;
    ``nr``, ``nd``, ``nq`` are the row lengths of ``qdd_r``, ``qd_r`` and ``q_r``)."""
    cdef Py_ssize_t i, j
    cdef double acc
    for i in range(nv):
        qdd[s * nv + i] = (qdd_r[s * nr + i] + kv * (qd_r[s * nd + i] - buffer[qd_at + s * nv + i])
                           + kq * (q_r[s * nq + i] - buffer[q_at + s * nv + i]))
    for i in range(nv):
        acc = 0.0
        for j in range(nv):
            acc += buffer[mass_at + (s * nv + i) * nv + j] * qdd[s * nv + j]
        torque[s * nv + i] = (acc + h_damping[i] * qdd[s * nv + i] + buffer[bias_at + s * nv + i]
                              - buffer[passive_at + s * nv + i])


cdef inline void _invert(const double* torque, Py_ssize_t nt, const double* buffer, Py_ssize_t qd_at,
                         Py_ssize_t current_at, Py_ssize_t nv, const cnp.int64_t* act_dof, const Motor* motors,
                         Py_ssize_t n, double* voltage, double* applied, cnp.npy_bool* saturated,
                         Py_ssize_t s) noexcept nogil:
    """Batch member ``s`` of the motor inversion for the torques ``torque[s]`` (rows ``nt`` wide).

        u = R (tau / (N K) - (1 - E) i) / E + K N qd,   tau clipped to the current limit first
    """
    cdef Py_ssize_t a, dof
    cdef double tau, qd, current, limit, tau_lim, emf, u
    cdef bint u_clipped
    for a in range(n):
        dof = act_dof[a]
        tau, qd, current = torque[s * nt + dof], buffer[qd_at + s * nv + dof], buffer[current_at + s * n + a]
        limit = motors[a].torque_limit_nm
        tau_lim = _clip(tau, -limit, limit)
        emf = motors[a].emf_v_per_rad_s * qd  # back-EMF K N qd (eq 11)
        u = motors[a].volts_per_nm * tau_lim - motors[a].carry_ohm * current + emf
        u_clipped = _apply(u, qd, current, &motors[a], &voltage[s * n + a], &applied[s * n + a])
        saturated[s * n + a] = u_clipped or tau_lim != tau


cdef int _check_drive(object buffer, Py_ssize_t need, object act_dof, object motors, Py_ssize_t nv) except -1:
    """The state buffer holds ``need`` floats, each motor's dof is one of ``nv`` joints, and there is one
    motor record per entry of ``act_dof``."""
    cdef Py_ssize_t a, n = dim(act_dof, 0)
    cdef const cnp.int64_t* ap = <const cnp.int64_t*> cnp.PyArray_DATA(<cnp.ndarray> act_dof)
    if dim(buffer, 0) < need:
        raise ValueError(f"buffer has {dim(buffer, 0)} floats, the state needs {need}")
    if len(motors) != n:
        raise ValueError(f"motors has {len(motors)} records for {n} motors (act_dof)")
    for a in range(n):
        if not 0 <= ap[a] < nv:
            raise ValueError(f"act_dof[{a}] = {ap[a]} is not a joint of {nv}")
    return 0


def command(buffer, at, h_damping, qdd_r, qd_r, q_r, double kv, double kq, torque_in, bint invert, act_dof,
            motors):
    """``(qdd*, Q_u, voltage, applied, saturated)`` of :func:`arm4dof.controllers.motor.command` on a state
    buffer (fields at the :class:`~arm4dof.controllers.layout.Offsets` ``at``): eq 53 unless ``torque_in``
    has rows (then qdd* has none and Q_u is ``torque_in``), then, if ``invert``, the motor inversion, motor
    a driving dof ``act_dof[a]``. A result not computed has no rows."""
    cdef const double* bp = f64(buffer, 1, "buffer")
    cdef const double* hp = f64(h_damping, 1, "h_damping")
    cdef const double* rp = f64(qdd_r, 2, "qdd_r")
    cdef const double* dp = f64(qd_r, 2, "qd_r")
    cdef const double* qp = f64(q_r, 2, "q_r")
    cdef const double* tin = f64(torque_in, 2, "torque_in")
    cdef const cnp.int64_t* ap = i64(act_dof, 1, "act_dof")
    cdef const Motor* mp = _motors(motors)
    cdef Py_ssize_t q_at = at.q, qd_at = at.qd, current_at = at.current_a, mass_at = at.mass
    cdef Py_ssize_t bias_at = at.bias_nm, passive_at = at.passive_nm
    cdef Py_ssize_t nv = dim(h_damping, 0), n = dim(act_dof, 0), s
    cdef bint given = dim(torque_in, 0) > 0
    cdef Py_ssize_t b = dim(torque_in, 0) if given else dim(qdd_r, 0)
    cdef Py_ssize_t rows = b if invert else 0
    _check_drive(buffer, max(q_at + b * nv, qd_at + b * nv, current_at + b * n, mass_at + b * nv * nv,
                             bias_at + b * nv, passive_at + b * nv), act_dof, motors, nv)
    if given:
        expect(torque_in, 1, nv, "torque_in")
    else:
        expect(qdd_r, 0, b, "qdd_r")
        expect(qdd_r, 1, nv, "qdd_r")
        expect(qd_r, 0, b, "qd_r")
        expect(qd_r, 1, nv, "qd_r")
        expect(q_r, 0, b, "q_r")
        expect(q_r, 1, nv, "q_r")
    qdd = empty_f64(2, 0 if given else b, nv)
    torque = torque_in if given else empty_f64(2, b, nv)
    voltage, applied, saturated = empty_f64(2, rows, n), empty_f64(2, rows, n), empty_bool(rows, n, 2)
    cdef double* qddp = <double*> cnp.PyArray_DATA(qdd)
    cdef double* tout = NULL if given else <double*> cnp.PyArray_DATA(torque)  # eq 53 writes here
    cdef const double* tp = tin if given else tout
    cdef Py_ssize_t nt = dim(torque, 1)
    cdef double* vp = <double*> cnp.PyArray_DATA(voltage)
    cdef double* pp = <double*> cnp.PyArray_DATA(applied)
    cdef cnp.npy_bool* sp = <cnp.npy_bool*> cnp.PyArray_DATA(saturated)
    cdef Py_ssize_t nr = dim(qdd_r, 1), nd = dim(qd_r, 1), nq = dim(q_r, 1)
    for s in range(b):
        if not given:
            _eq53(bp, q_at, qd_at, mass_at, bias_at, passive_at, hp, rp, dp, qp, nr, nd, nq, kv, kq, qddp, tout,
                  nv, s)
        if invert:
            _invert(tp, nt, bp, qd_at, current_at, nv, ap, mp, n, vp, pp, sp, s)
    return qdd, torque, voltage, applied, saturated


def forward_motors(u, buffer, Py_ssize_t qd_at, Py_ssize_t current_at, Py_ssize_t nv, act_dof, motors):
    """``(voltage, applied, saturated)``, each ``(B, n_act)``, for voltages ``u`` ``(B, n_act)``: the
    motors' step (eqs 9-11) at the joint speeds and currents read from a state buffer at ``qd_at`` and
    ``current_at`` (``nv`` joints)."""
    cdef const double* up = f64(u, 2, "u")
    cdef const double* bp = f64(buffer, 1, "buffer")
    cdef const cnp.int64_t* ap = i64(act_dof, 1, "act_dof")
    cdef const Motor* mp = _motors(motors)
    cdef Py_ssize_t b = dim(u, 0), n = dim(u, 1), s, a
    expect(act_dof, 0, n, "act_dof (as u's motors)")
    _check_drive(buffer, max(qd_at + b * nv, current_at + b * n), act_dof, motors, nv)
    voltage, applied, saturated = empty_f64(2, b, n), empty_f64(2, b, n), empty_bool(b, n, 2)
    cdef double* vp = <double*> cnp.PyArray_DATA(voltage)
    cdef double* pp = <double*> cnp.PyArray_DATA(applied)
    cdef cnp.npy_bool* sp = <cnp.npy_bool*> cnp.PyArray_DATA(saturated)
    cdef double qd, current
    for s in range(b):
        for a in range(n):
            qd, current = bp[qd_at + s * nv + ap[a]], bp[current_at + s * n + a]
            sp[s * n + a] = _apply(up[s * n + a], qd, current, &mp[a], &vp[s * n + a], &pp[s * n + a])
    return voltage, applied, saturated
