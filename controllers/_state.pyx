"""Compiled kernel of :mod:`arm4dof.controllers.state` (Cython, built at install; see setup.py).

The batch fields come live from MuJoCo: a ``mujoco.batch.Batch`` keeps ``time``, ``qpos``, ``qvel``
and ``act`` of one simulation beside the rest of its data, so their batch axis has a stride of its
own, and the warning counters are one field of a record. The fields are therefore read member by
member: each member's entries C-ordered, the batch axis at any stride (checked once per call).
"""

cimport numpy as cnp
from libc.math cimport isfinite

from _arrays cimport dim, empty_f64, f64, i64
from _arrays cimport ARM4DOF_SOURCE_SHA256

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


cdef inline const char* _members(object a, int ndim, str name, Py_ssize_t* step) except NULL:
    """The data of a float64 array of ``ndim`` dimensions whose members ``a[s]`` are C-ordered, with
    the byte stride of its batch axis in ``step``; TypeError naming ``name`` otherwise."""
    if not cnp.PyArray_Check(a):
        raise TypeError(f"{name} must be a numpy array, got {type(a).__name__}")
    cdef cnp.ndarray arr = <cnp.ndarray> a
    cdef Py_ssize_t k, expected = 8
    cdef bint members_c = True
    if cnp.PyArray_TYPE(arr) == cnp.NPY_FLOAT64 and cnp.PyArray_NDIM(arr) == ndim and cnp.PyArray_SIZE(arr) > 0:
        for k in range(ndim - 1, 0, -1):  # as numpy's own test: a length-1 axis may have any stride
            if cnp.PyArray_DIM(arr, k) != 1 and cnp.PyArray_STRIDE(arr, k) != expected:
                members_c = False
            expected *= cnp.PyArray_DIM(arr, k)
    if cnp.PyArray_TYPE(arr) != cnp.NPY_FLOAT64 or cnp.PyArray_NDIM(arr) != ndim or not members_c:
        obj = <object> arr
        raise TypeError(f"{name} must be a float64 array of {ndim} dimensions with C-ordered members, "
                        f"got {obj.dtype} of shape {obj.shape} and strides {obj.strides}")
    step[0] = cnp.PyArray_STRIDE(arr, 0)
    return <const char*> cnp.PyArray_DATA(arr)


cdef inline const char* _counters(object a, str name, Py_ssize_t* strides) except NULL:
    """The data of a 2-D int32 array at any strides (both, in bytes, into ``strides``)."""
    if not cnp.PyArray_Check(a):
        raise TypeError(f"{name} must be a numpy array, got {type(a).__name__}")
    cdef cnp.ndarray arr = <cnp.ndarray> a
    if cnp.PyArray_TYPE(arr) != cnp.NPY_INT32 or cnp.PyArray_NDIM(arr) != 2:
        obj = <object> arr
        raise TypeError(f"{name} must be an int32 array of 2 dimensions, got {obj.dtype} of shape {obj.shape}")
    strides[0], strides[1] = cnp.PyArray_STRIDE(arr, 0), cnp.PyArray_STRIDE(arr, 1)
    return <const char*> cnp.PyArray_DATA(arr)


cdef inline void _jacobians_at(const double* cdof, const double* cdof_dot, const double* p, const double* com,
                               const double* mask, const double* qd, double* jac, double* jac_dot, double* v,
                               Py_ssize_t n) noexcept nogil:
    """One member's J and Jdot (``(3, n)``, row-major) and J qd into ``v``, about ``o = p - com``.

        J^T row d    = cdof_lin[d] + cdof_ang[d] x o
        Jdot^T row d = cdof_dot_lin[d] + cdof_dot_ang[d] x o + cdof_ang[d] x (J qd)
    """
    cdef double o0 = p[0] - com[0], o1 = p[1] - com[1], o2 = p[2] - com[2]
    cdef double v0 = 0.0, v1 = 0.0, v2 = 0.0, w0, w1, w2, a0, a1, a2, j0, j1, j2
    cdef Py_ssize_t d
    cdef const double* c
    for d in range(n):
        c = cdof + 6 * d
        w0, w1, w2 = c[0], c[1], c[2]
        j0 = (c[3] + (w1 * o2 - w2 * o1)) * mask[d]
        j1 = (c[4] + (w2 * o0 - w0 * o2)) * mask[d]
        j2 = (c[5] + (w0 * o1 - w1 * o0)) * mask[d]
        jac[d], jac[n + d], jac[2 * n + d] = j0, j1, j2
        v0 += j0 * qd[d]
        v1 += j1 * qd[d]
        v2 += j2 * qd[d]
    for d in range(n):
        c = cdof + 6 * d
        w0, w1, w2 = c[0], c[1], c[2]
        c = cdof_dot + 6 * d
        a0, a1, a2 = c[0], c[1], c[2]
        jac_dot[d] = (c[3] + (a1 * o2 - a2 * o1) + (w1 * v2 - w2 * v1)) * mask[d]
        jac_dot[n + d] = (c[4] + (a2 * o0 - a0 * o2) + (w2 * v0 - w0 * v2)) * mask[d]
        jac_dot[2 * n + d] = (c[5] + (a0 * o1 - a1 * o0) + (w0 * v1 - w1 * v0)) * mask[d]
    v[0], v[1], v[2] = v0, v1, v2


cdef inline const double* _at(const char* data, Py_ssize_t step, Py_ssize_t s) noexcept nogil:
    """Member ``s`` of a batch field."""
    return <const double*> (data + s * step)


cdef inline cnp.int64_t _counted(const char* warnings, const Py_ssize_t* strides, const cnp.int64_t* columns,
                                 Py_ssize_t n_columns, Py_ssize_t s) noexcept nogil:
    """The sum of member ``s``'s counters in ``columns``."""
    cdef cnp.int64_t total = 0
    cdef Py_ssize_t c
    for c in range(n_columns):
        total += (<const cnp.int32_t*> (warnings + s * strides[0] + columns[c] * strides[1]))[0]
    return total


cdef object _rows_view(object buffer, Py_ssize_t start, Py_ssize_t b, Py_ssize_t n):
    """The ``(b, n)`` C-ordered view of ``buffer`` (a new float64 array) from float ``start`` on."""
    cdef cnp.npy_intp dims[2]
    dims[0], dims[1] = b, n
    view = cnp.PyArray_SimpleNewFromData(2, dims, cnp.NPY_FLOAT64,
                                         <void*> (<double*> cnp.PyArray_DATA(<cnp.ndarray> buffer) + start))
    cnp.set_array_base(<cnp.ndarray> view, buffer)
    return view


def batch_state(time, qpos, qvel, act, rows, bias, passive, cdof, cdof_dot, site_xpos, subtree_com,
                dense_index, qpos_index, act_index, Py_ssize_t site, Py_ssize_t root, dof_mask, warnings, columns):
    """``(buffer, q, qd, finite, total)``: every State array of the batch in one flat buffer laid out as
    :class:`~arm4dof.controllers.layout.StateLayout`, its q and qd blocks as ``(B, n)`` views of it (the
    fields every criterion reads), whether every q, qd and current is finite, and the sum of
    ``warnings[:, columns]``.

        M[i, j] = M_rows[dense_index[i n + j]]   (0 where the index is past the sparse rows)
        current[a] = act[act_index[a]]           (0 where the index is -1: no inductance)

    J, Jdot and J qd as :func:`_jacobians_at`. The first 11 arguments are the fields of
    ``BATCH_FIELDS`` (float64, each member C-ordered); ``warnings`` is int32 ``(B, mjNWARNING)``.
    """
    cdef Py_ssize_t st[11]
    cdef Py_ssize_t wst[2]
    cdef const char* tm = _members(time, 1, "time", &st[0])
    cdef const char* qp = _members(qpos, 2, "qpos", &st[1])
    cdef const char* qv = _members(qvel, 2, "qvel", &st[2])
    cdef const char* ac = _members(act, 2, "act", &st[3])
    cdef const char* mr = _members(rows, 2, "rows", &st[4])
    cdef const char* bi = _members(bias, 2, "bias", &st[5])
    cdef const char* pa = _members(passive, 2, "passive", &st[6])
    cdef const char* cd = _members(cdof, 3, "cdof", &st[7])
    cdef const char* cdd = _members(cdof_dot, 3, "cdof_dot", &st[8])
    cdef const char* sx = _members(site_xpos, 3, "site_xpos", &st[9])
    cdef const char* sc = _members(subtree_com, 3, "subtree_com", &st[10])
    cdef const cnp.int64_t* dense = i64(dense_index, 1, "dense_index")
    cdef const cnp.int64_t* qpi = i64(qpos_index, 1, "qpos_index")
    cdef const cnp.int64_t* aci = i64(act_index, 1, "act_index")
    cdef const double* mask = f64(dof_mask, 1, "dof_mask")
    cdef const char* warn = _counters(warnings, "warnings", wst)
    cdef const cnp.int64_t* cols = i64(columns, 1, "columns")
    cdef Py_ssize_t b = dim(qvel, 0), n = dim(qvel, 1), nnz = dim(rows, 1), n_act = dim(act_index, 0)
    cdef Py_ssize_t n_cols = dim(columns, 0), s, d, a, k
    cdef Py_ssize_t o_qd = b + b * n, o_i = o_qd + b * n, o_m = o_i + b * n_act, o_j = o_m + b * n * n
    cdef Py_ssize_t o_jd = o_j + b * 3 * n, o_bias = o_jd + b * 3 * n, o_pass = o_bias + b * n
    cdef Py_ssize_t o_tip = o_pass + b * n, o_v = o_tip + b * 3
    out = empty_f64(1, o_v + b * 3)
    cdef double* op = <double*> cnp.PyArray_DATA(out)
    cdef const double* p
    cdef cnp.int64_t total = 0
    cdef bint finite = True
    for s in range(b):
        total += _counted(warn, wst, cols, n_cols, s)
        op[s] = _at(tm, st[0], s)[0]
        for d in range(n):
            op[b + s * n + d], op[o_qd + s * n + d] = _at(qp, st[1], s)[qpi[d]], _at(qv, st[2], s)[d]
            op[o_bias + s * n + d], op[o_pass + s * n + d] = _at(bi, st[5], s)[d], _at(pa, st[6], s)[d]
        for a in range(n_act):
            op[o_i + s * n_act + a] = _at(ac, st[3], s)[aci[a]] if aci[a] >= 0 else 0.0
        for k in range(n * n):
            op[o_m + s * n * n + k] = _at(mr, st[4], s)[dense[k]] if dense[k] < nnz else 0.0
        p = _at(sx, st[9], s) + 3 * site
        _jacobians_at(_at(cd, st[7], s), _at(cdd, st[8], s), p, _at(sc, st[10], s) + 3 * root, mask,
                      op + o_qd + s * n, op + o_j + s * 3 * n, op + o_jd + s * 3 * n, op + o_v + 3 * s, n)
        op[o_tip + 3 * s], op[o_tip + 3 * s + 1], op[o_tip + 3 * s + 2] = p[0], p[1], p[2]
    for k in range(b, o_m):  # q, qd and the currents
        finite &= isfinite(op[k])
    return out, _rows_view(out, b, b, n), _rows_view(out, o_qd, b, n), finite, total
