"""Compiled kernel of :mod:`arm4dof.controllers.velocity` (Cython, built at install; see setup.py).

The whole resolution of one control step (eqs 50 and 52) for every batch member, reading the state's flat
buffer; each member is computed on its own with the functions of ``_small.pxd``, in the same order whatever B.
"""

cimport numpy as cnp
from libc.string cimport memset

from _arrays cimport Task, empty_f64, task_inputs, rows_or_null, state_buffer
from _arrays cimport ARM4DOF_SOURCE_SHA256
from _small cimport drift_rhs_at, half_quadratic_at, right_mul_rows_at, task_feedback_at
from _small_pinv cimport pinv3_prepare_at, pinv_solve_at
from _drive cimport drive_after

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


cdef inline void _derivative_terms(const double* xdd_cmd, const double* jac_dot, const double* qd_r,
                                   const double* lam, double* rhs, double* offset, Py_ssize_t n) noexcept nogil:
    """Eq 52's right-hand side and linear cost for one member: b = xdd* - Jdot qd_r, c = -Jdot^T lambda."""
    cdef Py_ssize_t i, j
    cdef double acc
    drift_rhs_at(xdd_cmd, jac_dot, qd_r, n, rhs)
    for j in range(n):
        acc = 0.0
        for i in range(3):
            acc += jac_dot[i * n + j] * lam[i]
        offset[j] = -acc


def resolve(buffer, at, x_ref, xd_ref, xdd_ref, winv, weight, limit_cost, double half_h, double kx,
            double threshold, double max_damping, drive=None):
    """``(qd_r, qdd_r, criterion, damping)``, ``(B, n)``, ``(B, n)``, ``(B,)``, ``(B,)``, of the velocity
    criterion for a state buffer (fields at the ``Offsets`` ``at``), ``(B, 3)`` reference rows, the shared
    W^-1 and W ``(n, n)`` and the barrier's ``(B, n)`` cost c (no rows: none):

        xd* = xd_ref(t - h/2) + k_x (x_ref - x),   xdd* = xdd_ref + k_x (xd_ref(t - h/2) - xd)
        qd_r = J_W^PI xd* with the cost c                                        (eq 50)
        qdd_r = solve of b = xdd* - Jdot qd_r with the cost -Jdot^T lambda        (eq 52, exact)
        criterion = 1/2 qd_r^T W qd_r                                           (eq 42)

    With ``drive`` (the tuple of ``Controller.drive_args``), the end of the step follows in the same call:
    ``(qdd*, Q_u, voltage, applied, saturated, tip_error)`` of ``_drive.pxd``'s ``drive_step`` for the joint
    reference (q, qd_r, qdd_r), appended to the result.
    """
    cdef Task t
    memset(&t, 0, sizeof(Task))  # filled by task_inputs (gcc cannot see that it returns only once it has)
    task_inputs(x_ref, xd_ref, xdd_ref, winv, weight, &t)
    cdef Py_ssize_t b = t.b, n = t.n, s
    cdef const double* cp = rows_or_null(limit_cost, b, n, "limit_cost")
    cdef const double* bp = state_buffer(buffer, at, b, n)
    cdef Py_ssize_t jac_at = at.jac, jd_at = at.jac_dot, tip_at = at.tip_m, tv_at = at.tip_velocity_m_s
    qd_r, qdd_r, criterion, damping = empty_f64(2, b, n), empty_f64(2, b, n), empty_f64(1, b), empty_f64(1, b)
    work = empty_f64(1, 5 * n + 39)  # one member's scratch, laid out below
    cdef double* qp = <double*> cnp.PyArray_DATA(qd_r)
    cdef double* ddp = <double*> cnp.PyArray_DATA(qdd_r)
    cdef double* crp = <double*> cnp.PyArray_DATA(criterion)
    cdef double* dap = <double*> cnp.PyArray_DATA(damping)
    cdef double* a = <double*> cnp.PyArray_DATA(work)
    cdef double* inner = a + 3 * n
    cdef double* inv = inner + 9
    cdef double* wc = inv + 9  # W^-1 c, then W^-1 of eq 52's cost (n each)
    cdef double* off = wc + n
    cdef double* cmd = off + n  # xd*, xdd*, eq 52's b, lambda (3 each)
    cdef double* scratch = cmd + 12  # 2 m
    cdef double* cmd2 = scratch + 6
    for s in range(b):
        task_feedback_at(t.x_ref + t.x_step * s, t.xd_ref + t.xd_step * s, t.xdd_ref + t.xdd_step * s,
                         bp + tip_at + 3 * s, bp + tv_at + 3 * s, half_h, kx, kx,
                         0.0, cmd, cmd + 3)
        dap[s] = pinv3_prepare_at(bp + jac_at + 3 * n * s, t.winv, n, threshold, max_damping, a, inner, inv)
        if cp != NULL:
            right_mul_rows_at(cp + n * s, t.winv, 1, n, n, wc)
        pinv_solve_at(a, bp + jac_at + 3 * n * s, inv, False, cmd, wc if cp != NULL else NULL, scratch, qp + n * s,
                      cmd + 9, 3, n)
        _derivative_terms(cmd + 3, bp + jd_at + 3 * n * s, qp + n * s, cmd + 9, cmd + 6, off, n)
        right_mul_rows_at(off, t.winv, 1, n, n, wc)
        pinv_solve_at(a, bp + jac_at + 3 * n * s, inv, False, cmd + 6, wc, scratch, ddp + n * s, cmd2, 3, n)
        crp[s] = half_quadratic_at(qp + n * s, t.weight, n)
    if drive is None:
        return qd_r, qdd_r, criterion, damping
    return (qd_r, qdd_r, criterion, damping) + drive_after(
        drive, bp, at, b, n, ddp, qp, bp + <Py_ssize_t> at.q, t.x_ref, t.x_step)
