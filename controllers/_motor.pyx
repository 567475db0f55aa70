"""Compiled kernels of :mod:`arm4dof.controllers.motor` (Cython, built at install; see setup.py).

Eq 53's torque and the motor inversion (eqs 9-11, the functions of ``_drive.pxd``) read the state through its
one flat buffer, at the offsets of :class:`~arm4dof.controllers.layout.Offsets`; the motors' constants are
the :data:`~arm4dof.controllers.robot.MotorConstants` records, read through a C struct of the same layout.
Every batch member is computed on its own, in the same order whatever B.
"""

cimport numpy as cnp

from _arrays cimport dim, empty_bool, empty_f64, expect, f64
from _arrays cimport ARM4DOF_SOURCE_SHA256
from _drive cimport Drive, apply_motor, drive_inputs, drive_step

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


cdef int _check_buffer(object buffer, Py_ssize_t need) except -1:
    """The state buffer holds ``need`` floats."""
    if dim(buffer, 0) < need:
        raise ValueError(f"buffer has {dim(buffer, 0)} floats, the state needs {need}")
    return 0


def command(buffer, at, h_damping, qdd_r, qd_r, q_r, double kv, double kq, torque_in, bint invert, act_dof,
            motors):
    """``(qdd*, Q_u, voltage, applied, saturated)`` of :func:`arm4dof.controllers.motor.command` on a state
    buffer (fields at the :class:`~arm4dof.controllers.layout.Offsets` ``at``): eq 53 unless ``torque_in``
    is given, any shape but ``NO_ARRAY``'s ``(0, 0)`` (then qdd* has no rows and Q_u is ``torque_in``, an empty
    batch's ``(0, nv)`` too), then, if ``invert``, the motor inversion, motor
    a driving dof ``act_dof[a]``. A result not computed has no rows. The arrays used have one row per
    simulation of the state (ValueError naming the array otherwise)."""
    cdef Drive d
    cdef const double* bp = f64(buffer, 1, "buffer")
    f64(h_damping, 1, "h_damping")  # its length is the joints'
    drive_inputs(h_damping, act_dof, motors, dim(h_damping, 0), &d)
    cdef const double* rp = f64(qdd_r, 2, "qdd_r")
    cdef const double* dp = f64(qd_r, 2, "qd_r")
    cdef const double* qp = f64(q_r, 2, "q_r")
    f64(torque_in, 2, "torque_in")
    cdef Py_ssize_t q_at = at.q, qd_at = at.qd, current_at = at.current_a, mass_at = at.mass
    cdef Py_ssize_t bias_at = at.bias_nm, passive_at = at.passive_nm
    cdef Py_ssize_t nv = d.nv, n = d.n
    cdef bint given = dim(torque_in, 0) > 0 or dim(torque_in, 1) > 0  # (0, nv): given, for an empty batch
    cdef Py_ssize_t b = dim(torque_in, 0) if given else dim(qdd_r, 0)
    if at.qd - at.q != b * nv:  # one row per simulation: more would read other fields as members' state
        raise ValueError(f"{'torque_in' if given else 'qdd_r'} has {b} rows for a state of "
                         f"{(at.qd - at.q) // nv} simulations")
    _check_buffer(buffer, max(q_at + b * nv, qd_at + b * nv, current_at + b * n, mass_at + b * nv * nv,
                              bias_at + b * nv, passive_at + b * nv))
    if given:
        expect(torque_in, 1, nv, "torque_in")
    else:
        for name, arr in (("qdd_r", qdd_r), ("qd_r", qd_r), ("q_r", q_r)):
            expect(arr, 0, b, name)
            expect(arr, 1, nv, name)
    qdd, torque, voltage, applied, saturated, _ = drive_step(bp, at, b, &d, rp, dp, qp, kv, kq, NULL, 0,
                                                             torque_in if given else None, invert)
    return qdd, torque, voltage, applied, saturated


def forward_motors(u, buffer, Py_ssize_t qd_at, Py_ssize_t current_at, Py_ssize_t nv, act_dof, motors):
    """``(voltage, applied, saturated)``, each ``(B, n_act)``, for voltages ``u`` ``(B, n_act)``: the
    motors' step (eqs 9-11) at the joint speeds and currents read from a state buffer at ``qd_at`` and
    ``current_at`` (``nv`` joints)."""
    cdef Drive d
    cdef const double* up = f64(u, 2, "u")
    cdef const double* bp = f64(buffer, 1, "buffer")
    drive_inputs(None, act_dof, motors, nv, &d)
    cdef Py_ssize_t b = dim(u, 0), n = dim(u, 1), s, a
    expect(act_dof, 0, n, "act_dof (as u's motors)")
    _check_buffer(buffer, max(qd_at + b * nv, current_at + b * n))
    voltage, applied, saturated = empty_f64(2, b, n), empty_f64(2, b, n), empty_bool(b, n, 2)
    cdef double* vp = <double*> cnp.PyArray_DATA(voltage)
    cdef double* pp = <double*> cnp.PyArray_DATA(applied)
    cdef cnp.npy_bool* sp = <cnp.npy_bool*> cnp.PyArray_DATA(saturated)
    cdef double qd, current
    for s in range(b):
        for a in range(n):
            qd, current = bp[qd_at + s * nv + d.act_dof[a]], bp[current_at + s * n + a]
            sp[s * n + a] = apply_motor(up[s * n + a], qd, current, &d.motors[a], &vp[s * n + a], &pp[s * n + a])
    return voltage, applied, saturated
