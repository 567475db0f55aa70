"""Typed input checks for the edges of the controllers: every message names what was wrong.

The constructors (gains, weights, synergy constraints), :meth:`Reference.of
<arm4dof.controllers.reference.Reference.of>` and :func:`~arm4dof.controllers.state.check_state`
call these on data that comes from a user; the control step itself trusts its inputs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from arm4dof.errors import ControllerInputError, ModelError, SingularJacobianError, UsageError

from .compiled import as_c_float64

__all__ = ["ControllerInputError", "ModelError", "SingularJacobianError", "check_finite", "check_gain",
           "check_positive_int", "check_spd", "check_weight", "is_int", "W_COND_MAX", "W_SCALE_RANGE"]


def check_finite(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """Return ``value`` as a C-ordered float64 array, or raise if it holds NaN or inf."""
    if value is None:  # numpy would make it a NaN
        raise ControllerInputError(f"{name} must be an array of numbers, got None")
    try:
        arr = as_c_float64(value)
    except (TypeError, ValueError) as exc:
        raise ControllerInputError(f"{name} must be an array of numbers: {exc}") from exc
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))
        raise ControllerInputError(f"{name} holds NaN or inf (first at index {tuple(int(i) for i in bad[0])})")
    return arr


def check_gain(name: str, value: float, *, positive: bool = False,
               error: type[UsageError] = ControllerInputError) -> float:
    """Return ``value`` as a float that is finite and >= 0 (> 0 if ``positive``): a gain, a weight, a sigma.

    Raises:
        ControllerInputError: (or ``error``) Naming it, if it is not such a number (a string or a bool is not
            one, though ``float`` would convert ``"50"`` and ``True``).
    """
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise error(f"{name} must be a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(number) or number < 0 or (positive and number == 0):
        raise error(f"{name} must be finite and {'> 0' if positive else '>= 0'}, got {value}")
    return number


def is_int(value: object) -> bool:
    """Whether ``value`` is a Python or numpy integer, and not a bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def check_positive_int(name: str, value: object, *, error: type[UsageError] = ControllerInputError) -> int:
    """Return ``value`` as an int, or raise ``error`` naming ``name`` for anything but an integer >= 1 (a bool
    included): a batch size, a count."""
    if not is_int(value) or value < 1:
        raise error(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def check_int_in(name: str, value: object, low: int, high: int, *, shown: str | None = None,
                 error: type[UsageError] = UsageError) -> int:
    """Return ``value`` as an int, or raise ``error`` naming ``name`` for anything but an integer in
    ``low .. high`` (a bool included); ``shown`` is the range as the message writes it (default ``low .. high``)."""
    if not is_int(value) or not low <= value <= high:
        raise error(f"{name} must be an integer in {shown or f'{low} .. {high}'}, got {value!r}")
    return int(value)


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
    wt = np.swapaxes(w, -1, -2)  # np.allclose(w, wt, rtol=1e-10, atol=1e-12) of finite arrays, without its 30 us
    if not (np.abs(w - wt) <= 1e-12 + 1e-10 * np.abs(wt)).all():
        raise ControllerInputError(f"{name} must be symmetric")
    try:
        return np.linalg.cholesky(w)
    except np.linalg.LinAlgError as exc:
        raise ControllerInputError(f"{name} must be positive definite") from exc


#: Largest condition number of a weight matrix W, the ratio of its extreme eigenvalues: past about 1e16 the
#: criteria's solves with W lose every digit and give NaN voltages, though W still has a Cholesky factor.
W_COND_MAX = 1e12
#: Range of W's largest eigenvalue [the criterion's units, kg m^2 for an inertia-like W]: far outside it the
#: solves with W and J over- or underflow (NaN from about 1e-110 for the velocity-level criteria).
W_SCALE_RANGE = (1e-50, 1e50)


def check_weight(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    """Return a criterion's weight matrix as a float ``(n, n)`` array after :func:`check_spd`, conditioned
    well enough for the criteria's solves (:data:`W_COND_MAX`, :data:`W_SCALE_RANGE`).

    Raises:
        ControllerInputError: If it is not finite, not ``(n, n)``, not symmetric, not positive definite,
            numerically singular or of an absurd scale.
    """
    w = check_finite(name, value)
    if w.shape != (n, n):
        raise ControllerInputError(f"{name} must be ({n}, {n}), got {w.shape}")
    check_spd(name, w, n)
    eig = np.linalg.eigvalsh(w)
    low, high = W_SCALE_RANGE
    if not low <= eig[-1] <= high:
        raise ControllerInputError(f"{name} has largest eigenvalue {eig[-1]:.3g}, outside {low:g} .. {high:g}: "
                                   "rescale it")
    if eig[0] <= 0 or eig[-1] / eig[0] > W_COND_MAX:
        raise ControllerInputError(f"{name} is numerically singular: its eigenvalues span {eig[0]:.3g} .. "
                                   f"{eig[-1]:.3g}, a condition number above {W_COND_MAX:g}")
    return w
