"""The environments' action: its box and the map onto the motors' limits, and the check of each action.

:func:`action_box` builds, once per environment, the action space of a voltage or torque action (raw, or
normalised to [-1, 1]) and the affine map of [-1, 1] onto the limits; :func:`check_action` turns each action
into one float64 array of the expected shape, real and finite, or raises :class:`ActionError`.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from arm4dof.controllers.robot import Robot
from arm4dof.errors import UsageError

__all__ = ["ActionBox", "ActionError", "SHOWN_POSITIONS", "action_box", "check_action"]


class ActionBox(NamedTuple):
    """An environment's action space and the affine map of [-1, 1] onto its limits."""

    #: The ``float32`` box the agent acts in: the limits, or [-1, 1] when normalised.
    space: spaces.Box
    #: Half the span of each limit [V or N m]: physical action = offset + scale * normalised action.
    scale: NDArray
    #: The middle of each limit [V or N m].
    offset: NDArray


def action_box(robot: Robot, mode: str, normalize: bool) -> ActionBox:
    """The action box of ``robot`` for ``mode`` ``"voltage"`` (each motor's ``ctrlrange`` [V]) or ``"torque"``
    (+-h = |N| K i_max of eq 12 [N m], 1e4 N m where h is unlimited), [-1, 1] when ``normalize``."""
    lo, hi = robot.ctrlrange_v[:, 0], robot.ctrlrange_v[:, 1]
    if mode == "torque":
        hi = np.where(np.isfinite(robot.joint_torque_limit_nm), robot.joint_torque_limit_nm, 1e4)
        lo = -hi
    scale, offset = (hi - lo) / 2.0, (hi + lo) / 2.0
    if normalize:
        nu = robot.model.nu
        lo, hi = -np.ones(nu), np.ones(nu)
    return ActionBox(spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32), scale, offset)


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
