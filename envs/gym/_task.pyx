"""Compiled kernel of :mod:`arm4dof.envs.gym.task` (Cython, built at install; see setup.py).

It loops over the simulations s of C-ordered arrays with a leading batch axis B; every sum runs
over the axes and motors in order, so a simulation's reward does not depend on the size of its batch.
"""

cimport numpy as cnp
from libc.math cimport sqrt

from _arrays cimport dim, empty_f64, f64, i64
from _arrays cimport ARM4DOF_SOURCE_SHA256

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)

cdef enum:
    _COLUMNS = 7  # of the score table: the six info keys, then the reward


cdef inline void _observe(const double* buffer, const cnp.int64_t* plan, Py_ssize_t rows, double* obs,
                          Py_ssize_t s) noexcept nogil:
    """Copy simulation s's state fields into its observation row: per plan row (buffer offset of the
    field, its size n per simulation, its start in the observation), ``n`` values from ``offset + s n``."""
    cdef Py_ssize_t row, j
    cdef cnp.int64_t at, n, start
    for row in range(rows):
        at, n, start = plan[row * 3], plan[row * 3 + 1], plan[row * 3 + 2]
        for j in range(n):
            obs[start + j] = buffer[at + s * n + j]


cdef inline double _effort(const double* voltage, const double* u_max, Py_ssize_t n) noexcept nogil:
    """``sum_a (u_a / u_max,a)^2`` of one simulation [-]."""
    cdef double effort = 0.0, r
    cdef Py_ssize_t a
    for a in range(n):
        r = voltage[a] / u_max[a]
        effort += r * r
    return effort


def score(buffer, plan, x, xd, xdd, Py_ssize_t tip, Py_ssize_t x_at, Py_ssize_t xd_at, Py_ssize_t xdd_at,
          Py_ssize_t size, energy, voltage, u_max, double dt, double w_x, double w_e, double w_u):
    """``(observation (B, size), table (B, 7))`` of one control period (see :class:`~arm4dof.envs.gym.task.Scoring`).

    The observation holds the state fields of ``plan`` (``(rows, 3)`` int64: buffer offset, size per
    simulation, observation start) read from the state's ``buffer``, then the reference ``x``, ``xd``,
    ``xdd`` ``(B, 3)`` at ``x_at``, ``xd_at``, ``xdd_at``; the tip is at ``tip``. The table's row:

        e = |x_ref - x|,  r_x = -w_x e,  r_E = -w_E E,  r_u = -w_u sum_a (u_a / u_max,a)^2
        (e, r_x, r_E, r_u, E / dt, E, r_x + r_E + r_u)

    with ``energy`` E ``(B,)`` [J], ``voltage`` u ``(B, n)`` [V] and ``u_max`` ``(n,)`` [V], all float64.
    """
    cdef const double* bp = f64(buffer, 1, "buffer")
    cdef const cnp.int64_t* pp = i64(plan, 2, "plan")
    cdef const double* xp = f64(x, 2, "x")
    cdef const double* xdp = f64(xd, 2, "xd")
    cdef const double* xddp = f64(xdd, 2, "xdd")
    cdef const double* ep = f64(energy, 1, "energy")
    cdef const double* up = f64(voltage, 2, "voltage")
    cdef const double* ump = f64(u_max, 1, "u_max")
    cdef Py_ssize_t b = dim(x, 0), rows = dim(plan, 0), n = dim(voltage, 1), s, i
    cdef Py_ssize_t xw = dim(x, 1), xdw = dim(xd, 1), xddw = dim(xdd, 1)
    obs, table = empty_f64(2, b, size), empty_f64(2, b, _COLUMNS)
    cdef double* op = <double*> cnp.PyArray_DATA(obs)
    cdef double* tp = <double*> cnp.PyArray_DATA(table)
    cdef double* o
    cdef double* t
    cdef double sq, d, error, r_x, r_e, r_u
    for s in range(b):
        o, t = op + s * size, tp + s * _COLUMNS
        _observe(bp, pp, rows, o, s)
        sq = 0.0
        for i in range(3):
            o[x_at + i], o[xd_at + i], o[xdd_at + i] = xp[s * xw + i], xdp[s * xdw + i], xddp[s * xddw + i]
            d = xp[s * xw + i] - o[tip + i]
            sq += d * d
        error = sqrt(sq)
        r_x, r_e, r_u = -w_x * error, -w_e * ep[s], -w_u * _effort(up + s * n, ump, n)
        t[0], t[1], t[2], t[3] = error, r_x, r_e, r_u
        t[4], t[5], t[6] = ep[s] / dt, ep[s], r_x + r_e + r_u
    return obs, table
