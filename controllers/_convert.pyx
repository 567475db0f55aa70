"""Compiled conversion of :mod:`arm4dof.controllers.compiled` (Cython, built at install; see setup.py).

Every kernel call converts its array arguments first; for the arrays that already are what the kernels
read, the test is a few C comparisons here instead of numpy's conversion machinery.
"""

cimport numpy as cnp
import numpy as np

from _arrays cimport ARM4DOF_SOURCE_SHA256, ref_layout

cnp.import_array()
SOURCE_SHA256 = ARM4DOF_SOURCE_SHA256.decode()  # checked at import (controllers/compiled.py)


def as_c_float64(value):
    """``value`` as a C-ordered float64 array, what the kernels read: no copy when it is one (an ``ndarray``
    itself, not a subclass, of native float64, C-contiguous), and a 0-d value stays 0-d
    (``np.ascontiguousarray`` makes it 1-d). Raises numpy's TypeError or ValueError for a value that is not
    numbers."""
    cdef cnp.ndarray arr
    if cnp.PyArray_CheckExact(value):
        arr = <cnp.ndarray> value
        if (cnp.PyArray_TYPE(arr) == cnp.NPY_FLOAT64 and cnp.PyArray_ISNOTSWAPPED(arr)
                and cnp.PyArray_IS_C_CONTIGUOUS(arr)):
            return value
    converted = np.asarray(value, dtype=np.float64)
    return converted if converted.flags.c_contiguous else converted.copy(order="C")


def as_ref_rows(value):
    """``value`` as the reference rows the kernels read (``_arrays.ref_rows``): with no copy when it is a 2-D
    ``ndarray`` itself of native, aligned float64 whose rows hold their entries adjacent, at any row stride (a
    reach broadcast to the batch has stride 0), else :func:`as_c_float64`'s C-ordered copy, made aligned
    (``as_c_float64`` passes an unaligned C-ordered array on uncopied; ``ref_rows`` refuses it)."""
    if cnp.PyArray_CheckExact(value) and ref_layout(<cnp.ndarray> value):
        return value
    converted = as_c_float64(value)
    return converted if cnp.PyArray_ISALIGNED(<cnp.ndarray> converted) else converted.copy()
