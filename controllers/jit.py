"""Compiled batch kernels: numba's ``njit`` with the options every kernel here shares.

A control step for B simulations is a chain of small operations on ``(B, 3, 4)``
and ``(B, 4)`` arrays. As whole-batch numpy calls each costs 3-5 µs inside the
stepping loop at B = 512 (per-call overhead, and caches that ``mj_step`` has just
evicted), and a step needs over a hundred of them. The hot, shared parts (the
kinematics of :meth:`~arm4dof.controllers.state.State.from_batch`, the 3x3 inner matrix of
the pseudoinverse and its solves, eq 53 and the motor inversion) are therefore
numba kernels instead: one loop over the leading batch axis each, the same code for a
batch of one (the environment) and of thousands (campaigns), so there is one
implementation of the math.

Options:
    cache: compiled once per machine, into ``__pycache__`` beside the source; later
        processes (campaign workers, Ray tasks) load the machine code.
    error_model="numpy": a division by zero gives inf or NaN, as in numpy, instead of raising.
"""

from __future__ import annotations

from pathlib import Path
from types import FrameType

import numba

__all__ = ["kernel", "in_numba", "interrupt_cause"]

_NUMBA_DIR = str(Path(numba.__file__).resolve().parent)


def kernel(func):
    """Compile ``func`` with numba: ``njit(cache=True, error_model="numpy")``."""
    return numba.njit(cache=True, error_model="numpy")(func)


def in_numba(frame: FrameType | None) -> bool:
    """Whether ``frame`` (a signal handler's) is numba's own Python code.

    A kernel call runs a little Python while it boxes its results (numba unpickles them
    there); an exception that a signal handler raises at that point comes out of the call
    as a ``SystemError``, so a handler should defer instead.
    """
    return frame is not None and frame.f_code.co_filename.startswith(_NUMBA_DIR)


def interrupt_cause(exc: BaseException) -> KeyboardInterrupt | None:
    """The ``KeyboardInterrupt`` a ``SystemError`` from a kernel call wraps (see :func:`in_numba`), if any."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None
