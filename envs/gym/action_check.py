"""The environments' action check: one float64 array of the expected shape, real and finite, or a typed error."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from arm4dof.errors import UsageError

__all__ = ["ActionError", "SHOWN_POSITIONS", "check_action"]


class ActionError(UsageError):
    """An action of the wrong shape, not real numbers (a bool, complex or text dtype), or holding NaN or inf."""


_FLOAT64 = np.dtype(np.float64)
#: The most positions of NaN or inf entries an :class:`ActionError` lists.
SHOWN_POSITIONS = 5


def check_action(action: Any, shape: tuple[int, ...]) -> NDArray:
    """Return ``action`` as float64 or raise :class:`ActionError`: a wrong shape, NaN or inf, or not
    real numbers (a bool, complex or text dtype; any integer or float dtype is converted)."""
    a = action if type(action) is np.ndarray and action.dtype is _FLOAT64 else _as_float64(action, shape)
    if a.shape != shape:
        raise ActionError(f"action must have shape {shape}, got {a.shape}")
    flat = a.reshape(-1)
    # fast path: a sum of Python floats, which never warns (an overflow is inf, and so is sent to the full test)
    if not math.isfinite(sum(flat.tolist())) and not np.isfinite(a).all():
        raise ActionError(_non_finite(a))
    return a


def _as_float64(action: Any, shape: tuple[int, ...]) -> NDArray:
    """``action`` (not a float64 array) as float64, if its dtype holds real numbers."""
    try:
        a = np.asarray(action)
    except (TypeError, ValueError) as exc:
        raise ActionError(f"action must be real numbers with shape {shape}: {exc}") from exc
    if a.dtype.kind not in "fiu" and a.dtype != object:  # bool (0/1 volts?), complex, text, dates
        raise ActionError(f"action must be real numbers (an integer or float dtype), got dtype {a.dtype}")
    try:
        return a.astype(np.float64)
    except (TypeError, ValueError) as exc:
        raise ActionError(f"action must be real numbers with shape {shape}: {exc}") from exc


def _non_finite(a: NDArray) -> str:
    """The message of an action holding NaN or inf: how many, and the first few positions (not the array)."""
    bad = ~np.isfinite(a)
    where = np.argwhere(bad)
    shown = ", ".join(f"{p.tolist()}={a[tuple(p)]}" for p in where[:SHOWN_POSITIONS])
    more = ", ..." if len(where) > SHOWN_POSITIONS else ""
    return f"action holds NaN or inf in {len(where)} of {a.size} entries, at {shown}{more}"
