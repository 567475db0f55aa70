"""Compiled kernels of :mod:`arm4dof.envs.core.rollout` (Cython, built at install; see setup.py).

Each kernel loops over the simulations s of C-ordered arrays with a leading batch axis B.
"""

cimport numpy as cnp

from _arrays cimport dim, expect, f64_out, flags, i64, i64_out
from _arrays cimport ARM4DOF_SOURCE_SHA256

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


def tick(step_count, clock_s, double h, active):
    """``k += 1`` and ``t += h`` (summed as MuJoCo sums its time) for the simulations in ``active`` (in place);
    ``step_count`` ``(B,)`` int64, ``clock_s`` ``(B,)`` float64, ``active`` ``(B,)`` bool."""
    cdef cnp.int64_t* kp = i64_out(step_count, 1, "step_count")
    cdef double* tp = f64_out(clock_s, 1, "clock_s")
    cdef const cnp.npy_bool* ap = flags(active, 1, "active")
    cdef Py_ssize_t b = dim(step_count, 0), s
    expect(clock_s, 0, b, "clock_s")
    expect(active, 0, b, "active")  # else read past its end
    for s in range(b):
        if ap[s]:
            kp[s] += 1
            tp[s] += h


def raised(now, reset, seen, active):
    """``(raised, any)``: per warning w of each ``active`` simulation s, whether the count
    ``now[s, w] + reset[s, w]`` passed ``seen[s, w]`` (``seen`` then takes it, in place), ``(B, W)`` bool
    (False for the others), and whether any did. The counts are ``(B, W)`` int64; ``active`` ``(B,)`` bool."""
    cdef const cnp.int64_t* np_ = i64(now, 2, "now")
    cdef const cnp.int64_t* rp = i64(reset, 2, "reset")
    cdef cnp.int64_t* sp = i64_out(seen, 2, "seen")
    cdef const cnp.npy_bool* ap = flags(active, 1, "active")
    cdef Py_ssize_t b = dim(seen, 0), nw = dim(seen, 1), now_w = dim(now, 1), reset_w = dim(reset, 1), s, w
    for arr, name in ((now, "now"), (reset, "reset")):  # else read past their ends
        expect(arr, 0, b, name)
        expect(arr, 1, nw, name)
    expect(active, 0, b, "active")
    cdef cnp.npy_intp dims[2]
    dims[0], dims[1] = b, nw
    out = cnp.PyArray_ZEROS(2, dims, cnp.NPY_BOOL, 0)
    cdef cnp.npy_bool* op = <cnp.npy_bool*> cnp.PyArray_DATA(out)
    cdef cnp.int64_t total
    cdef bint found = False
    for s in range(b):
        if ap[s]:
            for w in range(nw):
                total = np_[s * now_w + w] + rp[s * reset_w + w]
                op[s * nw + w] = total > sp[s * nw + w]
                sp[s * nw + w] = total
                found = found | op[s * nw + w]
    return out, found


cdef extern from *:
    """
    /* A clock that always reads 0 s, for MuJoCo's mjcb_time (envs/core/timers.py): exported, so that a
       process can install it through ctypes from this file without importing the module. */
    double arm4dof_zero_clock(void) { return 0.0; }
    """
    double arm4dof_zero_clock() noexcept nogil


def zero_clock_address():
    """The address of the C function ``double arm4dof_zero_clock(void)``, which returns 0.0 (see
    :mod:`arm4dof.envs.core.timers`)."""
    return <size_t> &arm4dof_zero_clock
