"""Typed input checks shared by the controllers: every message names what was wrong."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from arm4dof.errors import ControllerInputError, SingularJacobianError

__all__ = ["ControllerInputError", "SingularJacobianError", "check_finite", "check_spd"]




def check_finite(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """Return ``value`` as a float array, or raise if it holds NaN or inf."""
    arr = np.asarray(value, dtype=float)
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))
        raise ControllerInputError(f"{name} holds NaN or inf (first at index {tuple(bad[0])})")
    return arr


def check_spd(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    """Check a symmetric positive-definite weight and return its lower Cholesky factor.

    Args:
        name: Name used in the error message.
        value: Matrix of shape ``(n, n)`` or ``(B, n, n)``.
        n: Expected size.

    Raises:
        ControllerInputError: If the shape is wrong, it is not symmetric, or not positive definite.
    """
    w = check_finite(name, value)
    if w.shape[-2:] != (n, n) or w.ndim not in (2, 3):
        raise ControllerInputError(f"{name} must be ({n}, {n}) or (B, {n}, {n}), got {w.shape}")
    if not np.allclose(w, np.swapaxes(w, -1, -2), rtol=1e-10, atol=1e-12):
        raise ControllerInputError(f"{name} must be symmetric")
    try:
        return np.linalg.cholesky(w)
    except np.linalg.LinAlgError as exc:
        raise ControllerInputError(f"{name} must be positive definite") from exc

