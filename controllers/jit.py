"""Compiled batch kernels: numba's ``njit`` with the options every kernel here shares.

A control step for B simulations is a chain of small operations on ``(B, 3, 4)``
and ``(B, 4)`` arrays, each of which would be a separate whole-batch numpy call
with its own per-call overhead. The hot, shared parts (the kinematics of
:meth:`~arm4dof.controllers.state.State.from_batch`, the 3x3 inner matrix of the
pseudoinverse and its solves, the tip feedback, eq 53 and the motor inversion) are
therefore numba kernels: one loop over the leading batch axis each, the same code
for a batch of one (the environment) and of thousands (campaigns), so there is one
implementation of the math. ``docs/performance.md`` has the figures behind this choice.

A kernel may take a structured array (such as the
:data:`~arm4dof.controllers.robot.MotorConstants` records) and read a record's fields by
name: one argument, where a tuple of arrays would be unboxed array by array on every call.

Options:
    cache: compiled once per machine, into ``__pycache__`` beside the source; later
        processes (campaign workers, Ray tasks) load the machine code. numba keys the
        cache by the source file and its modification time, and the cached code names the
        module it was compiled in: after the package moved without its files changing
        (``controllers`` became ``arm4dof.controllers``), delete the ``*.nbi``/``*.nbc``
        files there or loading fails with ``No module named 'controllers'``.
    error_model="numpy": a division by zero gives inf or NaN, as in numpy, instead of raising.
"""

from __future__ import annotations

import numba

from arm4dof.interrupts import in_numba, interrupt_cause  # noqa: F401 - re-exported

__all__ = ["kernel", "in_numba", "interrupt_cause"]


def kernel(func=None, *, inline: bool = False):
    """Compile ``func`` with numba: ``njit(cache=True, error_model="numpy")``. ``@kernel(inline=True)``:
    a kernel that other kernels inline (numba's ``inline="always"``), so it is not compiled once more
    for them; called from Python, it compiles as any other."""
    options = dict(cache=True, error_model="numpy", inline="always" if inline else "never")
    return numba.njit(**options) if func is None else numba.njit(**options)(func)
