"""The task-space reference a controller tracks at one instant, batched.

    x_ref(t) [m],  xd_ref(t) [m/s],  xdd_ref(t) [m/s^2],  each (B, 3)
    xd_ref(t - h/2) = xd_ref(t) - h/2 xdd_ref(t)     (to first order: see Reference.lagged_velocity)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .compiled import as_ref_rows
from .errors import ControllerInputError, check_finite, check_positive_int

__all__ = ["Reference", "lagged_velocity"]

_FIELDS = ("x_m", "xd_m_s", "xdd_m_s2")


def lagged_velocity(velocity: NDArray, acceleration: NDArray, timestep_s: float) -> NDArray:
    """v(t - h/2) = v(t) - h/2 a(t) to first order, of any reference (task or joint space, any shape).

    MuJoCo's semi-implicit Euler advances positions with the new velocity, so the velocity in ``qvel`` at
    time t is the mean velocity of the step that ended at t, i.e. the velocity at t - h/2. Comparing it with
    the reference's v(t) would leave a tracking bias of order h a / k.
    """
    return velocity - 0.5 * timestep_s * acceleration


def _shape(value) -> tuple[int, ...]:
    """``value.shape`` of an array (read every step: the attribute, not :func:`numpy.shape`), else np.shape."""
    return value.shape if type(value) is np.ndarray else np.shape(value)


def _check_shape(name: str, shape: tuple[int, ...], batch: int) -> None:
    """Raise :class:`ControllerInputError` unless a reference field's ``shape`` is ``(3,)`` or ``(batch, 3)``."""
    if shape not in ((3,), (batch, 3)):
        raise ControllerInputError(f"reference {name} must be (3,) or ({batch}, 3) for {batch} simulations, got {shape}")


@dataclass(slots=True)  # built every step: a slotted record, read-only by convention
class Reference:
    """Task-space reference at the current time: x [m], xd [m/s], xdd [m/s^2].

    Each field is a float array of shape ``(B, 3)`` (a controller also broadcasts ``(3,)``).
    The fields are not checked here: :meth:`of` is the validating constructor for arrays
    from outside.
    """

    x_m: NDArray
    xd_m_s: NDArray
    xdd_m_s2: NDArray

    def lagged_velocity(self, timestep_s: float) -> NDArray:
        """xd_ref(t - h/2) = xd - h/2 xdd (:func:`lagged_velocity`)."""
        return lagged_velocity(self.xd_m_s, self.xdd_m_s2, timestep_s)

    def rows(self) -> tuple[NDArray, NDArray, NDArray]:
        """x, xd and xdd as the compiled kernels read them: float64 rows of adjacent entries at any row stride,
        so a reach broadcast to the batch is not copied (else a C-ordered copy: ``as_ref_rows``)."""
        return as_ref_rows(self.x_m), as_ref_rows(self.xd_m_s), as_ref_rows(self.xdd_m_s2)

    def broadcast(self, batch: int) -> "Reference":
        """This reference with every field broadcast to ``(batch, 3)`` (read-only views); values are not checked.

        Raises:
            ControllerInputError: Naming the field whose shape is neither ``(3,)`` nor ``(batch, 3)`` (a reference
                of another batch, say), as :meth:`of` does.
        """
        shape = (batch, 3)
        if _shape(self.x_m) == shape and _shape(self.xd_m_s) == shape and _shape(self.xdd_m_s2) == shape:
            return self
        for name in _FIELDS:
            _check_shape(name, _shape(getattr(self, name)), batch)
        return Reference(*(np.broadcast_to(getattr(self, name), shape) for name in _FIELDS))

    @classmethod
    def of(cls, x_m: ArrayLike, xd_m_s: ArrayLike, xdd_m_s2: ArrayLike, *, batch: int) -> "Reference":
        """Validate and broadcast a reference to ``(batch, 3)``.

        Raises:
            ControllerInputError: On a ``batch`` that is not an integer >= 1; naming the field that is
                missing (None), not finite or not ``(3,)``/``(batch, 3)``.
        """
        batch = check_positive_int("reference batch", batch)
        arrs = []
        for name, v in zip(_FIELDS, (x_m, xd_m_s, xdd_m_s2)):
            a = check_finite(f"reference {name}", v)
            _check_shape(name, a.shape, batch)
            arrs.append(np.broadcast_to(a, (batch, 3)))
        return cls(*arrs)
