"""Compiled kernel of :mod:`arm4dof.controllers.feedback` (Cython, built at install; see setup.py).

The tip feedback of every criterion, one batch member at a time over ``(B, 3)`` float64 arrays: C-ordered, but
the reference rows at any row stride (``_arrays.ref_rows``: 0 for one reach broadcast to the batch).
"""

cimport numpy as cnp

from _arrays cimport dim, empty_f64, expect, f64, ref_rows
from _small cimport task_feedback_at
from _arrays cimport ARM4DOF_SOURCE_SHA256

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


def task_commands(x_ref, xd_ref, xdd_ref, x, xd, double half_h, double kx, double kd, double kp):
    """``(xd*, xdd*)``, each ``(B, 3)``, with ``half_h`` = h / 2 [s] and xd_ref(t - h/2) = xd_ref - h/2 xdd_ref:

        xd* = xd_ref(t - h/2) + k_x (x_ref - x),   xdd* = xdd_ref + k_d (xd_ref(t - h/2) - xd) + k_p (x_ref - x)
    """
    cdef const double* xp = f64(x, 2, "x")
    cdef const double* dp = f64(xd, 2, "xd")
    cdef Py_ssize_t b = dim(x, 0), s, rs, vs, as_
    for name, arr in (("x", x), ("xd", xd)):
        expect(arr, 0, b, name)
        expect(arr, 1, 3, name)
    cdef const double* rp = ref_rows(x_ref, b, "x_ref", &rs)
    cdef const double* vp = ref_rows(xd_ref, b, "xd_ref", &vs)
    cdef const double* ap = ref_rows(xdd_ref, b, "xdd_ref", &as_)
    xd_cmd, xdd_cmd = empty_f64(2, b, 3), empty_f64(2, b, 3)
    cdef double* op = <double*> cnp.PyArray_DATA(xd_cmd)
    cdef double* pp = <double*> cnp.PyArray_DATA(xdd_cmd)
    for s in range(b):
        task_feedback_at(rp + rs * s, vp + vs * s, ap + as_ * s, xp + 3 * s, dp + 3 * s, half_h, kx, kd, kp, op + 3 * s,
                         pp + 3 * s)
    return xd_cmd, xdd_cmd
