"""Import of the compiled kernel modules, with a check that the build matches its sources.

The kernels are Cython modules (``*.pyx`` beside the Python modules) that ``setup.py`` compiles when
the package is installed. :func:`kernels` imports one and raises :class:`~arm4dof.errors.KernelBuildError`
when it was never built (a source tree used without installing it) or was built from other sources
than the ``.pyx`` beside it, the shared ``.pxd`` declarations or ``setup.py`` (edited, or checked out at another
commit, since the last build): calling
stale machine code would run other math than the source shows. An installed wheel ships no ``.pyx``,
so there is nothing to compare and the module is used as built.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from arm4dof.errors import KernelBuildError

from .source_hash import source_sha256

__all__ = ["as_c_float64", "as_ref_rows", "kernels"]

_PACKAGE_ROOT = Path(__file__).resolve().parent.parent
_REBUILD = "pip install -e . (or python setup.py build_ext --inplace) in the repository"


def kernels(name: str) -> ModuleType:
    """The compiled module ``arm4dof.<name>`` (``name`` like ``"controllers._linalg"``), checked.

    Raises:
        KernelBuildError: If it is not built, or its build is not of the sources beside it.
    """
    pyx = _PACKAGE_ROOT.joinpath(*name.split(".")).with_suffix(".pyx")
    try:
        module = importlib.import_module(f"arm4dof.{name}")
    except ImportError as exc:
        raise KernelBuildError(f"the compiled kernels arm4dof.{name} are not built ({exc}); they are compiled "
                               f"when the package is installed: {_REBUILD} (needs gcc and the Python "
                               "headers, Debian: apt-get install gcc python3-dev)") from exc
    if pyx.is_file() and getattr(module, "SOURCE_SHA256", None) != source_sha256(pyx):
        raise KernelBuildError(f"the compiled kernels {module.__file__} were built from other sources than "
                               f"{pyx} (edited or checked out since): rebuild them with {_REBUILD}")
    return module


#: The array a kernel takes for an optional ``(B, n)`` argument that is absent: no rows.
NO_ARRAY = np.empty((0, 0))


def optional_rows(value: NDArray | None) -> NDArray[np.float64]:
    """An optional kernel argument: ``value`` as :func:`as_c_float64` gives it, or :data:`NO_ARRAY` for None."""
    return NO_ARRAY if value is None else as_c_float64(value)


#: ``as_c_float64(value)``: ``value`` as a C-ordered float64 array, what the kernels read, with no copy when it
#: is one (an ``ndarray`` itself of native float64, C-contiguous); a 0-d value stays 0-d. Raises numpy's TypeError
#: or ValueError for a value that is not numbers. Compiled (``controllers/_convert.pyx``): it runs before every
#: kernel call.
as_c_float64 = kernels("controllers._convert").as_c_float64

#: ``as_ref_rows(value)``: ``value`` as the ``(B, 3)`` reference rows the kernels read, with no copy when each row's
#: entries are adjacent floats, whatever the rows' stride (0 for one reach broadcast to the batch); else
#: :data:`as_c_float64`'s C-ordered copy (``controllers/_convert.pyx``).
as_ref_rows = kernels("controllers._convert").as_ref_rows
