"""Compiled kernel of :mod:`arm4dof.controllers.geometric` (Cython, built at install; see setup.py).

One control period's step of the joint reference (eqs 35 and 37) for every batch member, reading the state's
flat buffer; each member is computed on its own with the functions of ``_small.pxd``.
"""

cimport numpy as cnp
from libc.string cimport memset

from _arrays cimport Task, empty_f64, task_inputs, rows, rows_or_null, state_buffer
from _arrays cimport ARM4DOF_SOURCE_SHA256
from _small cimport half_quadratic_at, right_mul_rows_at
from _small_pinv cimport pinv3_prepare_at, pinv_solve_at
from _drive cimport drive_after

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


cdef inline void _task_step_at(const double* x_ref, const double* xd_ref, const double* xdd_ref, const double* tip,
                               const double* jac, const double* q_now, const double* q, double h, double* rhs,
                               Py_ssize_t n) noexcept nogil:
    """One member's Delta x = x_ref(t + h) - (x + J (q_r - q)), x_ref(t + h) = x_ref + h xd_ref + h^2 / 2 xdd_ref."""
    cdef Py_ssize_t i, j
    cdef double acc, half_h2 = 0.5 * h * h
    for i in range(3):
        acc = 0.0
        for j in range(n):
            acc += jac[i * n + j] * (q_now[j] - q[j])
        rhs[i] = (x_ref[i] + h * xd_ref[i] + half_h2 * xdd_ref[i]) - (tip[i] + acc)


cdef inline void _differences_at(const double* q_now, const double* q_prev, const double* qd_prev,
                                 const double* step, double h, bint central, double* q_next, double* qd_r,
                                 double* qdd_r, Py_ssize_t n) noexcept nogil:
    """q_r(t + h) = q_r + Delta q, qd_r = (q_r - q_r(t - h)) / h and qdd_r by eq 37 (``central`` or backward)."""
    cdef Py_ssize_t j
    for j in range(n):
        q_next[j] = q_now[j] + step[j]
        qd_r[j] = (q_now[j] - q_prev[j]) / h
        if central:
            qdd_r[j] = (q_next[j] - 2.0 * q_now[j] + q_prev[j]) / (h * h)
        else:
            qdd_r[j] = (qd_r[j] - qd_prev[j]) / h


def resolve(buffer, at, x_ref, xd_ref, xdd_ref, q_now, q_prev, qd_prev, winv, weight, limit_cost, double h,
            bint central, double threshold, double max_damping, drive=None):
    """``(q_next, qd_r, qdd_r, criterion, damping)``, ``(B, n)`` x 3, ``(B,)``, ``(B,)``: one step of the
    geometric criterion's joint reference q_r (``q_now``, with ``q_prev`` = q_r(t - h) and ``qd_prev`` the
    last qd_r, each ``(B, n)``) for a state buffer (fields at the ``Offsets`` ``at``), ``(B, 3)`` reference
    rows, the shared W^-1 and W ``(n, n)`` and the barrier's ``(B, n)`` cost (no rows: none):

        Delta q = argmin 1/2 Delta q^T W Delta q + c^T Delta q  s.t.  J Delta q = Delta x       (eqs 27-28, 35)
        qd_r = (q_r - q_r(t - h)) / h,  qdd_r = (q_r(t + h) - 2 q_r + q_r(t - h)) / h^2 (central)
                                          or (qd_r - qd_r(t - h)) / h (backward, eq 37 as printed)
        criterion = 1/2 Delta q^T W Delta q

    With ``drive`` (the tuple of ``Controller.drive_args``), the end of the step follows in the same call:
    ``(qdd*, Q_u, voltage, applied, saturated, tip_error)`` of ``_drive.pxd``'s ``drive_step`` for the joint
    reference (``q_now``, qd_r, qdd_r), appended to the result.
    """
    cdef Task t
    memset(&t, 0, sizeof(Task))  # filled by task_inputs (gcc cannot see that it returns only once it has)
    task_inputs(x_ref, xd_ref, xdd_ref, winv, weight, &t)
    cdef Py_ssize_t b = t.b, n = t.n, s
    cdef const double* np_ = rows(q_now, b, n, "q_now")
    cdef const double* pp = rows(q_prev, b, n, "q_prev")
    cdef const double* dp = rows(qd_prev, b, n, "qd_prev")
    cdef const double* lp = rows_or_null(limit_cost, b, n, "limit_cost")
    cdef const double* bp = state_buffer(buffer, at, b, n)
    cdef Py_ssize_t q_at = at.q, jac_at = at.jac, tip_at = at.tip_m
    q_next, qd_r, qdd_r = empty_f64(2, b, n), empty_f64(2, b, n), empty_f64(2, b, n)
    criterion, damping = empty_f64(1, b), empty_f64(1, b)
    work = empty_f64(1, 5 * n + 30)  # one member's scratch, laid out below
    cdef double* xp = <double*> cnp.PyArray_DATA(q_next)
    cdef double* vrp = <double*> cnp.PyArray_DATA(qd_r)
    cdef double* arp = <double*> cnp.PyArray_DATA(qdd_r)
    cdef double* crp = <double*> cnp.PyArray_DATA(criterion)
    cdef double* dap = <double*> cnp.PyArray_DATA(damping)
    cdef double* a = <double*> cnp.PyArray_DATA(work)
    cdef double* inner = a + 3 * n
    cdef double* inv = inner + 9
    cdef double* wc = inv + 9  # W^-1 c (n)
    cdef double* step = wc + n  # Delta q (n)
    cdef double* rhs = step + n  # Delta x, lambda (3 each)
    cdef double* scratch = rhs + 6  # 2 m
    for s in range(b):
        _task_step_at(t.x_ref + t.x_step * s, t.xd_ref + t.xd_step * s, t.xdd_ref + t.xdd_step * s,
                      bp + tip_at + 3 * s, bp + jac_at + 3 * n * s, np_ + n * s,
                      bp + q_at + n * s, h, rhs, n)
        dap[s] = pinv3_prepare_at(bp + jac_at + 3 * n * s, t.winv, n, threshold, max_damping, a, inner, inv)
        if lp != NULL:
            right_mul_rows_at(lp + n * s, t.winv, 1, n, n, wc)
        pinv_solve_at(a, bp + jac_at + 3 * n * s, inv, False, rhs, wc if lp != NULL else NULL, scratch, step,
                      rhs + 3, 3, n)
        _differences_at(np_ + n * s, pp + n * s, dp + n * s, step, h, central, xp + n * s, vrp + n * s, arp + n * s, n)
        crp[s] = half_quadratic_at(step, t.weight, n)
    if drive is None:
        return q_next, qd_r, qdd_r, criterion, damping
    return (q_next, qd_r, qdd_r, criterion, damping) + drive_after(
        drive, bp, at, b, n, arp, vrp, np_, t.x_ref, t.x_step)
