"""Compiled kernel of :mod:`arm4dof.controllers.feedback` (Cython, built at install; see setup.py).

The tip feedback of every criterion, one batch member at a time over C-ordered ``(B, 3)`` float64 arrays.
"""

cimport numpy as cnp

from _arrays cimport dim, empty_f64, f64
from _small cimport task_feedback_at
from _arrays cimport ARM4DOF_SOURCE_SHA256

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


def task_commands(x_ref, xd_ref, xdd_ref, x, xd, double half_h, double kx, double kd, double kp):
    """``(xd*, xdd*)``, each ``(B, 3)``, with ``half_h`` = h / 2 [s] and xd_ref(t - h/2) = xd_ref - h/2 xdd_ref:

        xd* = xd_ref(t - h/2) + k_x (x_ref - x),   xdd* = xdd_ref + k_d (xd_ref(t - h/2) - xd) + k_p (x_ref - x)
    """
    cdef const double* rp = f64(x_ref, 2, "x_ref")
    cdef const double* vp = f64(xd_ref, 2, "xd_ref")
    cdef const double* ap = f64(xdd_ref, 2, "xdd_ref")
    cdef const double* xp = f64(x, 2, "x")
    cdef const double* dp = f64(xd, 2, "xd")
    cdef Py_ssize_t b = dim(x, 0), s
    xd_cmd, xdd_cmd = empty_f64(2, b, 3), empty_f64(2, b, 3)
    cdef double* op = <double*> cnp.PyArray_DATA(xd_cmd)
    cdef double* pp = <double*> cnp.PyArray_DATA(xdd_cmd)
    for s in range(b):
        task_feedback_at(rp + 3 * s, vp + 3 * s, ap + 3 * s, xp + 3 * s, dp + 3 * s, half_h, kx, kd, kp, op + 3 * s,
                         pp + 3 * s)
    return xd_cmd, xdd_cmd
