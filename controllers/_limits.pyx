"""Compiled kernels of :mod:`arm4dof.controllers.limits` (Cython, built at install; see setup.py).

The barrier's gradient dP/dq and the hard clamp of the joint acceleration, one loop over the leading
batch axis B of C-ordered arrays each: q, qd, qdd and a_max ``(B, n)``, the ranges ``(n,)`` (float64,
``limited`` bool). n is taken from q. ``min`` and ``max`` keep Python's choice of argument (the first
one unless the second is strictly smaller or larger), so a NaN falls through as it did in Python.
"""

cimport numpy as cnp
from libc.math cimport fabs, isfinite, sqrt

from _arrays cimport dim, empty_bool, empty_f64, f64, f64_out, flags
from _arrays cimport ARM4DOF_SOURCE_SHA256, py_max, py_min

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


cdef inline void _gradient_into(const double* q, const double* low, const double* high,
                                const cnp.npy_bool* limited, double margin, double d_min, double* out,
                                Py_ssize_t n) noexcept nogil:
    """dP/dq of one sample into ``out[:n]``, 0 on the unlimited joints.

        d = max(1 - |q - c| / r, d_min),  dP/dq = sgn(q - c) (1 / d - 1 / d0) / r  where d < d0
    """
    cdef Py_ssize_t j
    cdef double half, offset, d
    for j in range(n):
        out[j] = 0.0
        if not limited[j]:
            continue
        half = 0.5 * (high[j] - low[j])
        offset = q[j] - 0.5 * (high[j] + low[j])
        d = py_max(1.0 - fabs(offset) / half, d_min)
        if d < margin:
            out[j] = (1.0 if offset >= 0.0 else -1.0) * (1.0 / d - 1.0 / margin) / half


def limit_gradient(q, low, high, limited, double margin, double d_min, out):
    """dP/dq of one sample ``q`` ``(n,)`` into ``out`` ``(n,)``, the distance taken >= ``d_min``."""
    cdef const double* qp = f64(q, 1, "q")
    cdef const double* lp = f64(low, 1, "low")
    cdef const double* hp = f64(high, 1, "high")
    cdef const cnp.npy_bool* mp = flags(limited, 1, "limited")
    cdef double* op = f64_out(out, 1, "out")
    _gradient_into(qp, lp, hp, mp, margin, d_min, op, dim(q, 0))


def limit_cost(q, low, high, limited, double margin, double d_min, double gain):
    """``gain dP/dq`` of every sample of ``q`` ``(B, n)``, a new ``(B, n)``."""
    cdef const double* qp = f64(q, 2, "q")
    cdef const double* lp = f64(low, 1, "low")
    cdef const double* hp = f64(high, 1, "high")
    cdef const cnp.npy_bool* mp = flags(limited, 1, "limited")
    cdef Py_ssize_t b = dim(q, 0), n = dim(q, 1), s, j
    out = empty_f64(2, b, n)
    cdef double* op = <double*> cnp.PyArray_DATA(out)
    for s in range(b):
        _gradient_into(qp + s * n, lp, hp, mp, margin, d_min, op + s * n, n)
        for j in range(n):
            op[s * n + j] *= gain
    return out


cdef inline double _speed_bound(double dist, double speed, double decel, double h, double brake) noexcept nogil:
    """v_max(d) [rad/s] at the distance ``dist`` left to a limit, for a joint at ``speed`` towards it:

        v_max = min(d / tau, max(sqrt(2 a_max d), v - 2 a_max h))   (d / tau alone: d <= 0, or a_max
                                                                      not finite and positive)
    """
    if dist <= 0.0 or not decel > 0.0 or not isfinite(decel):
        return dist / brake
    return py_min(dist / brake, py_max(sqrt(2.0 * decel * dist), speed - 2.0 * decel * h))


def clamp(q, qd, qdd, low, high, limited, decel, double h, double brake):
    """``(qdd', clamped)``: ``qdd`` ``(B, n)`` clipped per sample so that qd + h qdd' lies in
    [-v_max(q - low), v_max(high - q)] (a_max ``decel`` ``(B, n)``), and which samples it clipped ``(B,)``."""
    cdef const double* qp = f64(q, 2, "q")
    cdef const double* vp = f64(qd, 2, "qd")
    cdef const double* ap = f64(qdd, 2, "qdd")
    cdef const double* lp = f64(low, 1, "low")
    cdef const double* hp = f64(high, 1, "high")
    cdef const cnp.npy_bool* mp = flags(limited, 1, "limited")
    cdef const double* dp = f64(decel, 2, "decel")
    cdef Py_ssize_t b = dim(q, 0), n = dim(q, 1), s, j, k
    out, clamped = empty_f64(2, b, n), empty_bool(b)
    cdef double* op = <double*> cnp.PyArray_DATA(out)
    cdef cnp.npy_bool* cp = <cnp.npy_bool*> cnp.PyArray_DATA(clamped)
    cdef double lo, hi
    for s in range(b):
        cp[s] = False
        for j in range(n):
            k = s * n + j
            op[k] = ap[k]
            if not mp[j]:
                continue
            lo = (-_speed_bound(qp[k] - lp[j], -vp[k], dp[k], h, brake) - vp[k]) / h
            hi = (_speed_bound(hp[j] - qp[k], vp[k], dp[k], h, brake) - vp[k]) / h
            if ap[k] < lo or ap[k] > hi:
                op[k] = py_min(py_max(ap[k], lo), hi)
                cp[s] = True
    return out, clamped
