# The end of a control step, shared by the kernel modules (cimported, compiled into each): eq 53's torque
# for a joint reference and the inversion of the <dcmotor> actuators (eqs 9-11), for one batch member at a
# time. controllers/_motor.pyx runs it on its own; a criterion's kernel runs it right after its resolution,
# so that one compiled call makes the whole step.

cimport numpy as cnp
from cpython.ref cimport PyObject, Py_INCREF, Py_XDECREF

from _arrays cimport dim, empty_bool, empty_f64, f64, i64


ctypedef packed struct Motor:
    # One MotorConstants record (controllers/robot.py): nine float64 fields, in the dtype's order.
    double torque_limit_nm
    double volts_per_nm
    double carry_ohm
    double emf_v_per_rad_s
    double amps_per_volt
    double current_kept
    double nm_per_amp
    double voltage_low_v
    double voltage_high_v


cdef extern from *:
    """
    /* The last dtype found to be laid out as Motor, held (a reference owned here) so that its address
       cannot be reused. */
    static PyObject* arm4dof_motor_dtype = NULL;
    """
    PyObject* arm4dof_motor_dtype


cdef inline const Motor* motors_of_array(object motors) except NULL:
    """The records of a C-contiguous 1-D array whose dtype is laid out as :c:type:`Motor`."""
    global arm4dof_motor_dtype
    if not cnp.PyArray_Check(motors) or cnp.PyArray_NDIM(<cnp.ndarray> motors) != 1 \
            or not cnp.PyArray_IS_C_CONTIGUOUS(<cnp.ndarray> motors):
        raise TypeError(f"motors must be a C-contiguous 1-D MotorConstants array, got {motors!r}")
    dt = motors.dtype
    if <PyObject*> dt != arm4dof_motor_dtype:
        names = ("torque_limit_nm", "volts_per_nm", "carry_ohm", "emf_v_per_rad_s", "amps_per_volt",
                 "current_kept", "nm_per_amp", "voltage_low_v", "voltage_high_v")
        f8 = cnp.PyArray_DescrFromType(cnp.NPY_FLOAT64)
        laid_out = dt.itemsize == sizeof(Motor) and dt.names == names
        for k in range(len(names) if laid_out else 0):  # a loop: Cython cannot compile a generator in a .pxd
            laid_out = laid_out and dt.fields[names[k]][0] == f8 and dt.fields[names[k]][1] == 8 * k
        if not laid_out:
            raise TypeError(f"motors must have the MotorConstants dtype {names} of float64, got {dt}")
        Py_INCREF(dt)
        Py_XDECREF(arm4dof_motor_dtype)
        arm4dof_motor_dtype = <PyObject*> dt
    return <const Motor*> cnp.PyArray_DATA(<cnp.ndarray> motors)


cdef struct Drive:
    # The robot's constants the end of a step reads: h D of eq 53 (nv), each motor's dof (n) and record (n).
    const double* h_damping
    const cnp.int64_t* act_dof
    const Motor* motors
    Py_ssize_t nv
    Py_ssize_t n


cdef inline int drive_inputs(object h_damping, object act_dof, object motors, Py_ssize_t nv, Drive* out) except -1:
    """Check and point ``out`` at the robot's h D ``(nv,)`` (None: not read, NULL), the motors' dofs ``(n,)``
    int64, each one of the ``nv`` joints, and the motors' records."""
    cdef Py_ssize_t a
    out.h_damping = NULL
    if h_damping is not None:
        out.h_damping = f64(h_damping, 1, "h_damping")
        if dim(h_damping, 0) != nv:
            raise ValueError(f"h_damping has {dim(h_damping, 0)} entries for {nv} joints")
    out.act_dof, out.motors = i64(act_dof, 1, "act_dof"), motors_of_array(motors)
    out.nv, out.n = nv, dim(act_dof, 0)
    if len(motors) != out.n:
        raise ValueError(f"motors has {len(motors)} records for {out.n} motors (act_dof)")
    for a in range(out.n):
        if not 0 <= out.act_dof[a] < out.nv:
            raise ValueError(f"act_dof[{a}] = {out.act_dof[a]} is not a joint of {out.nv}")
    return 0


cdef inline double clip(double x, double low, double high) noexcept nogil:
    """``min(max(x, low), high)`` with Python's comparisons (a NaN ``x`` stays NaN)."""
    if low > x:
        x = low
    if high < x:
        x = high
    return x


cdef inline bint apply_motor(double u, double qd, double current, const Motor* m, double* u_clip,
                             double* applied) noexcept nogil:
    """One motor's step for voltage ``u`` at joint speed ``qd`` and current ``i``: the clipped voltage
    into ``u_clip``, the joint torque it applies into ``applied``; true if either was clipped.

        u' = clip(u, ctrlrange),   i+ = E/R (u' - K N qd) + (1 - E) i,   tau = clip(N K i+, +-N K i_max)
    """
    cdef double limit = m.torque_limit_nm
    cdef double emf = m.emf_v_per_rad_s * qd  # back-EMF K N qd (eq 11)
    u_clip[0] = clip(u, m.voltage_low_v, m.voltage_high_v)
    cdef double i_next = (u_clip[0] - emf) * m.amps_per_volt + m.current_kept * current
    cdef double tau = m.nm_per_amp * i_next
    applied[0] = clip(tau, -limit, limit)
    return u_clip[0] != u or applied[0] != tau


cdef inline void eq53_at(const double* q, const double* qd, const double* mass, const double* bias,
                         const double* passive, const double* h_damping, const double* qdd_r, const double* qd_r,
                         const double* q_r, double kv, double kq, double* qdd, double* torque,
                         Py_ssize_t nv) noexcept nogil:
    """One member of eq 53 (every pointer at that member's row): qdd* into ``qdd`` and Q_u into ``torque``.

        qdd* = qdd_r + k_v (qd_r - qd) + k_q (q_r - q),   Q_u = (M + h D) qdd* + qfrc_bias - qfrc_passive
    """
    cdef Py_ssize_t i, j
    cdef double acc
    for i in range(nv):
        qdd[i] = qdd_r[i] + kv * (qd_r[i] - qd[i]) + kq * (q_r[i] - q[i])
    for i in range(nv):
        acc = 0.0
        for j in range(nv):
            acc += mass[i * nv + j] * qdd[j]
        torque[i] = acc + h_damping[i] * qdd[i] + bias[i] - passive[i]


cdef inline void invert_at(const double* torque, const double* qd, const double* current, const Drive* d,
                           double* voltage, double* applied, cnp.npy_bool* saturated) noexcept nogil:
    """One member of the motor inversion for the joint torques ``torque`` (every pointer at its row).

        u = R (tau / (N K) - (1 - E) i) / E + K N qd,   tau clipped to the current limit first
    """
    cdef Py_ssize_t a, dof
    cdef double tau, speed, amps, limit, tau_lim, u
    cdef const Motor* m
    for a in range(d.n):
        dof, m = d.act_dof[a], &d.motors[a]
        tau, speed, amps = torque[dof], qd[dof], current[a]
        limit = m.torque_limit_nm
        tau_lim = clip(tau, -limit, limit)
        u = m.volts_per_nm * tau_lim - m.carry_ohm * amps + m.emf_v_per_rad_s * speed  # + back-EMF (eq 11)
        saturated[a] = apply_motor(u, speed, amps, m, &voltage[a], &applied[a]) or tau_lim != tau


cdef inline tuple drive_step(const double* bp, object at, Py_ssize_t b, const Drive* d, const double* qdd_r,
                             const double* qd_r, const double* q_r, double kv, double kq, const double* x_ref,
                             Py_ssize_t x_step, object torque_in=None, bint invert=True):
    """``(qdd*, Q_u, voltage, applied, saturated, tip_error)``, ``(b, nv)`` x 2, ``(b, n)`` x 3, ``(b, 3)``: the
    end of a step for the joint reference rows ``qdd_r``, ``qd_r``, ``q_r`` ``(b, nv)`` on a checked state
    buffer (fields at the ``Offsets`` ``at``): eq 53, the motor inversion and x_ref - x for the ``(b, 3)`` rows
    ``x_ref``, member s's at ``x_step * s`` floats. Given the torques ``torque_in`` (a C-ordered float64
    ``(b, nv)`` array), Q_u is that array, qdd* has no rows and eq 53 is not run (the reference rows are not
    read). A result not computed has no rows: the
    motors' without ``invert``, the tip error for a NULL ``x_ref``."""
    cdef Py_ssize_t nv = d.nv, n = d.n, s, i
    cdef Py_ssize_t q_at = at.q, qd_at = at.qd, current_at = at.current_a, mass_at = at.mass
    cdef Py_ssize_t bias_at = at.bias_nm, passive_at = at.passive_nm, tip_at = at.tip_m
    cdef bint given = torque_in is not None
    cdef Py_ssize_t rows = b if invert else 0
    qdd, tip_error = empty_f64(2, 0 if given else b, nv), empty_f64(2, b if x_ref != NULL else 0, 3)
    torque = torque_in if given else empty_f64(2, b, nv)
    voltage, applied, saturated = empty_f64(2, rows, n), empty_f64(2, rows, n), empty_bool(rows, n, 2)
    cdef double* qddp = <double*> cnp.PyArray_DATA(qdd)
    cdef double* tp = <double*> cnp.PyArray_DATA(torque)
    cdef double* ep = <double*> cnp.PyArray_DATA(tip_error)
    cdef double* vp = <double*> cnp.PyArray_DATA(voltage)
    cdef double* pp = <double*> cnp.PyArray_DATA(applied)
    cdef cnp.npy_bool* sp = <cnp.npy_bool*> cnp.PyArray_DATA(saturated)
    for s in range(b):
        if not given:
            eq53_at(bp + q_at + nv * s, bp + qd_at + nv * s, bp + mass_at + nv * nv * s, bp + bias_at + nv * s,
                    bp + passive_at + nv * s, d.h_damping, qdd_r + nv * s, qd_r + nv * s, q_r + nv * s, kv, kq,
                    qddp + nv * s, tp + nv * s, nv)
        if invert:
            invert_at(tp + nv * s, bp + qd_at + nv * s, bp + current_at + n * s, d, vp + n * s, pp + n * s,
                      sp + n * s)
        for i in range(3 if x_ref != NULL else 0):
            ep[3 * s + i] = x_ref[x_step * s + i] - bp[tip_at + 3 * s + i]
    return qdd, torque, voltage, applied, saturated, tip_error


cdef inline tuple drive_after(object drive, const double* bp, object at, Py_ssize_t b, Py_ssize_t nv,
                              const double* qdd_r, const double* qd_r, const double* q_r, const double* x_ref,
                              Py_ssize_t x_step, object torque_in=None):
    """:func:`drive_step` for a criterion's ``drive`` argument, the tuple ``(h_damping, act_dof, motors, kv,
    kq)`` of :meth:`arm4dof.controllers.base.Controller.drive_args` (checked here), on its checked state
    buffer of ``b`` simulations of ``nv`` joints (and the torques ``torque_in`` it computed, if it did)."""
    cdef Drive d
    if not isinstance(drive, tuple) or len(<tuple> drive) != 5:
        raise TypeError(f"drive must be the tuple (h_damping, act_dof, motors, kv, kq), got {drive!r}")
    h_damping, act_dof, motors, kv, kq = <tuple> drive
    drive_inputs(h_damping, act_dof, motors, nv, &d)
    return drive_step(bp, at, b, &d, qdd_r, qd_r, q_r, kv, kq, x_ref, x_step, torque_in)
