# Argument checks and allocation shared by the Cython kernel modules (cimported, compiled into each).
#
# A kernel reads its arrays through raw pointers, so each array argument is checked once per call:
# a numpy array of float64 (or int64, bool), C-contiguous, of the expected number of dimensions, and
# writeable when the kernel writes into it. A mismatch raises TypeError naming the argument. Shapes
# that one array's extents imply for another are checked with :func:`expect` (a ValueError naming both).

cimport numpy as cnp


cdef inline cnp.ndarray _checked(object a, int ndim, int typenum, bint out, str name):
    if not cnp.PyArray_Check(a):
        raise TypeError(f"{name} must be a numpy array, got {type(a).__name__}")
    cdef cnp.ndarray arr = <cnp.ndarray> a
    if cnp.PyArray_TYPE(arr) != typenum or not cnp.PyArray_IS_C_CONTIGUOUS(arr) or cnp.PyArray_NDIM(arr) != ndim:
        obj = <object> arr
        raise TypeError(f"{name} must be a C-contiguous {cnp.PyArray_DescrFromType(typenum)} array of {ndim} "
                        f"dimensions, got {obj.dtype} of shape {obj.shape} (C-contiguous: "
                        f"{bool(cnp.PyArray_IS_C_CONTIGUOUS(arr))})")
    if out and not cnp.PyArray_ISWRITEABLE(arr):
        raise TypeError(f"{name} must be writeable")
    return arr


cdef inline double* f64(object a, int ndim, str name) except NULL:
    """The data of a C-contiguous float64 array of ``ndim`` dimensions, read only."""
    return <double*> cnp.PyArray_DATA(_checked(a, ndim, cnp.NPY_FLOAT64, False, name))


cdef inline double* f64_out(object a, int ndim, str name) except NULL:
    """As :func:`f64`, for an array the kernel writes into."""
    return <double*> cnp.PyArray_DATA(_checked(a, ndim, cnp.NPY_FLOAT64, True, name))


cdef inline cnp.npy_intp dim(object a, int i):
    """Length of axis ``i`` of a checked array."""
    return cnp.PyArray_DIM(<cnp.ndarray> a, i)


cdef inline int expect(object a, int axis, cnp.npy_intp size, str name) except -1:
    """Raise ValueError unless axis ``axis`` of checked array ``a`` has ``size`` entries (what the kernel reads)."""
    if cnp.PyArray_DIM(<cnp.ndarray> a, axis) != size:
        raise ValueError(f"{name} must have {size} entries along axis {axis}, got shape {(<object> a).shape}")
    return 0


cdef inline cnp.ndarray empty_f64(int nd, cnp.npy_intp d0, cnp.npy_intp d1=0, cnp.npy_intp d2=0):
    """A new C-ordered float64 array of shape ``(d0,)``, ``(d0, d1)`` or ``(d0, d1, d2)``."""
    cdef cnp.npy_intp dims[3]
    dims[0], dims[1], dims[2] = d0, d1, d2
    return cnp.PyArray_EMPTY(nd, dims, cnp.NPY_FLOAT64, 0)


cdef inline cnp.ndarray empty_bool(cnp.npy_intp d0, cnp.npy_intp d1=0, int nd=1):
    """A new C-ordered bool array of shape ``(d0,)`` or ``(d0, d1)``."""
    cdef cnp.npy_intp dims[2]
    dims[0], dims[1] = d0, d1
    return cnp.PyArray_EMPTY(nd, dims, cnp.NPY_BOOL, 0)


cdef inline cnp.int64_t* i64(object a, int ndim, str name) except NULL:
    """The data of a C-contiguous int64 array of ``ndim`` dimensions, read only."""
    return <cnp.int64_t*> cnp.PyArray_DATA(_checked(a, ndim, cnp.NPY_INT64, False, name))


cdef inline cnp.int64_t* i64_out(object a, int ndim, str name) except NULL:
    """As :func:`i64`, for an array the kernel writes into."""
    return <cnp.int64_t*> cnp.PyArray_DATA(_checked(a, ndim, cnp.NPY_INT64, True, name))


cdef inline cnp.npy_bool* flags(object a, int ndim, str name) except NULL:
    """The data of a C-contiguous bool array of ``ndim`` dimensions, read only."""
    return <cnp.npy_bool*> cnp.PyArray_DATA(_checked(a, ndim, cnp.NPY_BOOL, False, name))


cdef inline cnp.npy_bool* flags_out(object a, int ndim, str name) except NULL:
    """As :func:`flags`, for an array the kernel writes into."""
    return <cnp.npy_bool*> cnp.PyArray_DATA(_checked(a, ndim, cnp.NPY_BOOL, True, name))


cdef inline double py_max(double acc, double v) noexcept nogil:
    """Python's ``max(acc, v)``: ``v`` only if it is greater (a NaN ``v`` leaves ``acc``, a NaN ``acc`` stays)."""
    return v if v > acc else acc


cdef inline double py_min(double acc, double v) noexcept nogil:
    """Python's ``min(acc, v)``: ``v`` only if it is smaller."""
    return v if v < acc else acc


# The SHA-256 of the module's sources (its .pyx, this file and setup.py) when it was compiled, set by setup.py:
# :mod:`arm4dof.controllers.compiled` compares it with the sources beside it at import (a stale build).
cdef extern from *:
    """
    #ifndef ARM4DOF_SOURCE_SHA256
    #define ARM4DOF_SOURCE_SHA256 ""
    #endif
    """
    const char* ARM4DOF_SOURCE_SHA256


from cpython.ref cimport PyObject, Py_INCREF, Py_XDECREF

cdef extern from *:
    """
    /* The last Offsets found consistent, for b simulations of n joints, held (a reference owned here) so that
       its address cannot be reused. */
    static PyObject* arm4dof_checked_offsets = NULL;
    static Py_ssize_t arm4dof_checked_b = -1, arm4dof_checked_n = -1;
    """
    PyObject* arm4dof_checked_offsets
    Py_ssize_t arm4dof_checked_b, arm4dof_checked_n


cdef inline Py_ssize_t motors_of(object at, Py_ssize_t b):
    """The motors of a state laid out at the ``Offsets`` ``at`` for ``b`` simulations: the current block's
    length per simulation."""
    return (at.mass - at.current_a) // max(b, 1)


cdef inline int _check_offsets(object at, Py_ssize_t b, Py_ssize_t n) except -1:
    """Raise ValueError unless ``at`` is the layout of controllers/layout.py for ``b`` simulations of ``n``
    joints: the fields back to back in their order from 0, each ``b`` times its size (``n_act`` motors
    from the current block). Checked once per Offsets object, then trusted by identity."""
    global arm4dof_checked_offsets, arm4dof_checked_b, arm4dof_checked_n
    if <PyObject*> at == arm4dof_checked_offsets and b == arm4dof_checked_b and n == arm4dof_checked_n:
        return 0  # a NamedTuple is immutable: checked once for this b and n
    if min(at) < 0:
        raise ValueError(f"state offsets must be >= 0, got {at}")
    if at.qd - at.q != b * n:
        raise ValueError(f"the state's offsets are for {(at.qd - at.q) // max(b, 1)} joints of {b} simulations, "
                         f"the kernel's arrays for {n}")
    cdef Py_ssize_t n_act = motors_of(at, b)
    cdef tuple sizes = (1, n, n, n_act, n * n, 3 * n, 3 * n, n, n, 3, 3)
    cdef Py_ssize_t k, start = 0
    for k in range(len(sizes)):
        if at[k] != start:
            raise ValueError(f"state offsets {at} are not the layout of {b} simulations of {n} joints and "
                             f"{n_act} motors (field {k} should start at {start})")
        start += b * <Py_ssize_t> sizes[k]
    Py_INCREF(at)
    Py_XDECREF(arm4dof_checked_offsets)
    arm4dof_checked_offsets, arm4dof_checked_b, arm4dof_checked_n = <PyObject*> at, b, n
    return 0


cdef inline const double* state_buffer(object buffer, object at, Py_ssize_t b, Py_ssize_t n) except NULL:
    """The data of a state buffer of ``b`` simulations of ``n`` joints laid out at the ``Offsets`` ``at``
    (controllers/layout.py), after checking that the offsets are that layout and that the buffer holds
    every field, up to the last one (``tip_velocity_m_s``, three floats a simulation)."""
    cdef const double* bp = f64(buffer, 1, "buffer")
    _check_offsets(at, b, n)
    cdef Py_ssize_t need = at.tip_velocity_m_s + 3 * b
    if dim(buffer, 0) < need:
        raise ValueError(f"buffer has {dim(buffer, 0)} floats, a state of {b} simulations needs {need}")
    return bp


cdef inline const double* rows(object a, Py_ssize_t b, Py_ssize_t n, str name) except? NULL:
    """The data of a required ``(b, n)`` float64 array (any b, 0 included)."""
    cdef const double* p = f64(a, 2, name)
    expect(a, 0, b, name)
    expect(a, 1, n, name)
    return p


cdef inline const double* rows_or_null(object a, Py_ssize_t b, Py_ssize_t n, str name) except? NULL:
    """The data of an optional ``(b, n)`` float64 array, NULL for one with no rows (absent)."""
    cdef const double* p = f64(a, 2, name)
    if dim(a, 0) == 0:
        return NULL
    expect(a, 0, b, name)
    expect(a, 1, n, name)
    return p


cdef inline Py_ssize_t ref_batch(object a):
    """B of an array of reference rows: the length of its first axis if it is a 2-D array, else 0 (whatever
    it is, :func:`ref_rows` then names what is wrong with it)."""
    return dim(a, 0) if cnp.PyArray_Check(a) and cnp.PyArray_NDIM(<cnp.ndarray> a) == 2 else 0


cdef inline bint ref_layout(cnp.ndarray arr) noexcept:
    """Whether ``arr`` is laid out as :func:`ref_rows` reads it: native, aligned float64 of 2 dimensions, each
    row's entries adjacent and the rows a whole number of floats apart (with no entries any strides do, and
    with one row any row stride, as in numpy's own contiguity test)."""
    if (cnp.PyArray_TYPE(arr) != cnp.NPY_FLOAT64 or cnp.PyArray_NDIM(arr) != 2 or not cnp.PyArray_ISNOTSWAPPED(arr)
            or not cnp.PyArray_ISALIGNED(arr)):
        return False
    if cnp.PyArray_SIZE(arr) == 0:
        return True
    return cnp.PyArray_STRIDE(arr, 1) == 8 and (cnp.PyArray_DIM(arr, 0) <= 1 or cnp.PyArray_STRIDE(arr, 0) % 8 == 0)


cdef inline const double* ref_rows(object a, Py_ssize_t b, str name, Py_ssize_t* step) except NULL:
    """The data of a ``(b, 3)`` float64 array of reference rows, each row's three floats adjacent and the rows
    at any stride, whose length in floats goes into ``step`` (0: one row broadcast to every member, as
    ``numpy.broadcast_to`` makes it; 3: C-ordered). TypeError or ValueError naming ``name`` otherwise."""
    if not cnp.PyArray_Check(a):
        raise TypeError(f"{name} must be a numpy array, got {type(a).__name__}")
    cdef cnp.ndarray arr = <cnp.ndarray> a
    if not ref_layout(arr):
        obj = <object> arr
        raise TypeError(f"{name} must be a float64 array of 2 dimensions with adjacent entries in each row, "
                        f"aligned and in native byte order, got {obj.dtype.str} of shape {obj.shape} and strides "
                        f"{obj.strides} (aligned: {obj.flags.aligned})")
    expect(a, 0, b, name)
    expect(a, 1, 3, name)
    step[0] = cnp.PyArray_STRIDE(arr, 0) // 8 if cnp.PyArray_DIM(arr, 0) > 1 else 0
    return <const double*> cnp.PyArray_DATA(arr)


cdef struct Task:
    # The arguments every 3-row pseudoinverse criterion's step takes besides the state: the reference rows
    # (x, xd, xdd: (b, 3) each, member s's row at s times its step in floats: ref_rows) and its shared
    # weight W with W^-1 ((n, n) each).
    const double* x_ref
    const double* xd_ref
    const double* xdd_ref
    Py_ssize_t x_step
    Py_ssize_t xd_step
    Py_ssize_t xdd_step
    const double* winv
    const double* weight
    Py_ssize_t b
    Py_ssize_t n


cdef inline int task_inputs(object x_ref, object xd_ref, object xdd_ref, object winv, object weight,
                            Task* out) except -1:
    """Check and point ``out`` at a criterion step's reference rows (:func:`ref_rows`) and weights (b from
    x_ref, n from winv)."""
    out.winv, out.weight = f64(winv, 2, "winv"), f64(weight, 2, "weight")
    out.n = dim(winv, 0)
    out.b = ref_batch(x_ref)
    out.x_ref = ref_rows(x_ref, out.b, "x_ref", &out.x_step)
    out.xd_ref = ref_rows(xd_ref, out.b, "xd_ref", &out.xd_step)
    out.xdd_ref = ref_rows(xdd_ref, out.b, "xdd_ref", &out.xdd_step)
    expect(winv, 1, out.n, "winv")
    expect(weight, 0, out.n, "weight")
    expect(weight, 1, out.n, "weight")
    return 0
