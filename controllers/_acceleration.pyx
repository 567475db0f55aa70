"""Compiled kernel of :mod:`arm4dof.controllers.acceleration` (Cython, built at install; see setup.py).

The whole resolution of one control step (eq 63 with null-space damping) for every batch member, reading the
state's flat buffer; each member is computed on its own with the functions of ``_small.pxd``.
"""

cimport numpy as cnp
from libc.string cimport memset

from _arrays cimport Task, empty_f64, task_inputs, rows_or_null, state_buffer
from _arrays cimport ARM4DOF_SOURCE_SHA256
from _small cimport dot_at, drift_rhs_at, half_quadratic_at, right_mul_rows_at, task_feedback_at
from _small_pinv cimport pinv3_prepare_at, pinv_solve_at
from _drive cimport drive_after

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


cdef inline void _problem_at(const double* xdd_cmd, const double* jac_dot, const double* qd, const double* w,
                             double null_damping, const double* limit_cost, double* rhs, double* cost,
                             Py_ssize_t n) noexcept nogil:
    """One member's right-hand side b = xdd* - Jdot qd and linear cost c = k_n W qd (+ the barrier's)."""
    cdef Py_ssize_t i
    drift_rhs_at(xdd_cmd, jac_dot, qd, n, rhs)
    for i in range(n):
        cost[i] = null_damping * dot_at(w + i * n, qd, n)
        if limit_cost != NULL:
            cost[i] += limit_cost[i]


def resolve(buffer, at, x_ref, xd_ref, xdd_ref, winv, weight, limit_cost, double half_h, double kd, double kp,
            double null_damping, double threshold, double max_damping, drive=None):
    """``(qdd, criterion, damping)``, ``(B, n)``, ``(B,)``, ``(B,)``, of the acceleration criterion for a
    state buffer (fields at the ``Offsets`` ``at``), ``(B, 3)`` reference rows, the shared W^-1 and W
    ``(n, n)`` and the barrier's ``(B, n)`` cost (no rows: none):

        xdd* = xdd_ref + k_d (xd_ref(t - h/2) - xd) + k_p (x_ref - x)
        qdd = argmin 1/2 qdd^T W qdd + c^T qdd  s.t.  J qdd = xdd* - Jdot qd,   c = k_n W qd (+ barrier)
            = J_W^PI (xdd* - Jdot qd) - (I - J_W^PI J) k_n qd                     (eq 63 + damping)
        criterion = 1/2 qdd^T W qdd                                              (eq 55)

    With ``drive`` (the tuple of ``Controller.drive_args``), the end of the step follows in the same call:
    ``(qdd*, Q_u, voltage, applied, saturated, tip_error)`` of ``_drive.pxd``'s ``drive_step`` for the joint
    reference (q, qd, qdd), appended to the result.
    """
    cdef Task t
    memset(&t, 0, sizeof(Task))  # filled by task_inputs (gcc cannot see that it returns only once it has)
    task_inputs(x_ref, xd_ref, xdd_ref, winv, weight, &t)
    cdef Py_ssize_t b = t.b, n = t.n, s
    cdef const double* lp = rows_or_null(limit_cost, b, n, "limit_cost")
    cdef const double* bp = state_buffer(buffer, at, b, n)
    cdef Py_ssize_t qd_at = at.qd, jac_at = at.jac, jd_at = at.jac_dot, tip_at = at.tip_m
    cdef Py_ssize_t tv_at = at.tip_velocity_m_s
    qdd, criterion, damping = empty_f64(2, b, n), empty_f64(1, b), empty_f64(1, b)
    work = empty_f64(1, 5 * n + 36)  # one member's scratch, laid out below
    cdef double* qp = <double*> cnp.PyArray_DATA(qdd)
    cdef double* crp = <double*> cnp.PyArray_DATA(criterion)
    cdef double* dap = <double*> cnp.PyArray_DATA(damping)
    cdef double* a = <double*> cnp.PyArray_DATA(work)
    cdef double* inner = a + 3 * n
    cdef double* inv = inner + 9
    cdef double* cost = inv + 9  # c, then W^-1 c (n each)
    cdef double* wc = cost + n
    cdef double* cmd = wc + n  # xd* (unused), xdd*, b, lambda (3 each)
    cdef double* scratch = cmd + 12  # 2 m
    for s in range(b):
        task_feedback_at(t.x_ref + t.x_step * s, t.xd_ref + t.xd_step * s, t.xdd_ref + t.xdd_step * s,
                         bp + tip_at + 3 * s, bp + tv_at + 3 * s, half_h, 0.0, kd,
                         kp, cmd, cmd + 3)
        _problem_at(cmd + 3, bp + jd_at + 3 * n * s, bp + qd_at + n * s, t.weight, null_damping,
                    lp + n * s if lp != NULL else NULL, cmd + 6, cost, n)
        dap[s] = pinv3_prepare_at(bp + jac_at + 3 * n * s, t.winv, n, threshold, max_damping, a, inner, inv)
        right_mul_rows_at(cost, t.winv, 1, n, n, wc)
        pinv_solve_at(a, bp + jac_at + 3 * n * s, inv, False, cmd + 6, wc, scratch, qp + n * s, cmd + 9, 3, n)
        crp[s] = half_quadratic_at(qp + n * s, t.weight, n)
    if drive is None:
        return qdd, criterion, damping
    return (qdd, criterion, damping) + drive_after(
        drive, bp, at, b, n, qp, bp + qd_at, bp + <Py_ssize_t> at.q, t.x_ref, t.x_step)
