"""Geometric (Delta q) criterion, section 3.1, eqs 27-38.

    I = 1/2 Delta q^T W Delta q  subject to  Delta x = J Delta q                 (eqs 27-28)
    Delta q = J_W^PI Delta x                                                     (eq 35)
    qd_r = (q_r(t) - q_r(t - h)) / h                                             (eq 37)
    qdd_r = (qd_r(t) - qd_r(t - h)) / h = (q_r(t) - 2 q_r(t - h) + q_r(t - 2h)) / h^2   (eq 37, "backward")
       or (q_r(t + h) - 2 q_r(t) + q_r(t - h)) / h^2                                 ("central", the default)
    Q_u from the dynamic model (eq 38/53) with qdd* = qdd_r + k_v (qd_r - qd) + k_q (q_r - q)

Eq 37 differences backwards twice, so its qdd_r(t) is the acceleration of t - h: the
printed form lags the joint reference by one step, which the joint PD then corrects. The
central difference (the one step ahead is known: it is q_r(t + h) of eq 35) has no lag;
``difference="backward"`` gives eq 37 as printed. The README's table lists what each costs.

The controller keeps its own joint reference q_r and steps it each control
period towards the next reference point, linearised about the measured arm:
``Delta x = x_ref(t + h) - (x + J (q_r - q))``. The measured tip enters through
``x``, so the reference never drifts from the task; the joint PD makes the arm
follow q_r in every direction, the null space included. On a model with limited joints the step's
cost holds the barrier's c = h g W dP/dq (:mod:`~arm4dof.controllers.limits`, g = ``limit_gain``
[1/s]): Delta q gains -(I - J_W^PI J) h g dP/dq, the velocity criterion's null-space term times h.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .base import Controller, Resolution
from .compiled import kernels, optional_rows
from .errors import ControllerInputError, check_weight
from .reference import Reference
from .robot import Robot
from .state import State

_geometric = kernels("controllers._geometric")  # controllers/_geometric.pyx, compiled at install

__all__ = ["DIFFERENCES", "GeometricController"]

#: Ways to form qdd_r from the joint reference (module docstring).
DIFFERENCES = ("central", "backward")


class GeometricController(Controller):
    """Minimum weighted joint displacement per control period (eq 27).

    Args:
        robot: The arm.
        weight: Any SPD W of shape ``(n, n)``; default the identity.
        difference: ``"central"`` (default) or ``"backward"`` (eq 37 as printed) for qdd_r.
        **kwargs: Gains ``kq`` [1/s^2], ``kv`` [1/s] and damping options of
            :class:`~arm4dof.controllers.base.Controller`.

    Raises:
        ControllerInputError: On a W that is not SPD of the right size, or a bad option.
    """

    name = "geometric"
    ENDS_STEP = True

    def __init__(self, robot: Robot, *, weight: ArrayLike | None = None, difference: str = "central",
                 **kwargs) -> None:
        super().__init__(robot, **kwargs)
        self.weight = np.eye(robot.nv) if weight is None else check_weight("W", weight, robot.nv)
        if not isinstance(difference, str) or difference not in DIFFERENCES:  # an array would compare elementwise
            raise ControllerInputError(f"difference must be one of {list(DIFFERENCES)}, got {difference!r}")
        self.difference = difference
        self._central = difference == "central"  # read every step
        self._q_now: NDArray | None = None
        self._q_prev: NDArray | None = None
        self._qd_prev: NDArray | None = None
        self._restart = np.zeros(0, dtype=np.int64)  # members whose q_r starts again at the next call

    def options(self) -> dict[str, Any]:
        """:meth:`Controller.options` plus the W used (the identity unless given) and ``difference``."""
        return {**super().options(), "weight": self.weight.tolist(), "difference": self.difference}

    def reset(self, ids: NDArray | None = None) -> None:
        """Forget the joint reference (of members ``ids`` only, when given); the next call restarts it from
        the measured arm."""
        if ids is None or self._q_now is None:
            self._q_now = self._q_prev = self._qd_prev = None
            self._restart = np.zeros(0, dtype=np.int64)
        else:
            self._restart = np.union1d(self._restart, np.asarray(ids, dtype=np.int64))

    def resolve(self, state: State, ref: Reference) -> Resolution:
        """Advance q_r by eq 35 and difference it by eq 37, in one compiled pass (``controllers/_geometric.pyx``)."""
        return self._resolve(state, ref)[0]

    def _resolve(self, state: State, ref: Reference, drive: bool = False) -> tuple[Resolution, tuple]:
        """:meth:`resolve`, and with ``drive`` the end of the step from the same call (``ENDS_STEP``)."""
        h, c = self.robot.timestep_s, np.ascontiguousarray
        fresh = self._q_now is None or self._q_now.shape != (state.batch_size, state.layout.n)
        if fresh:  # copies: a state built from a caller's arrays keeps them, and q_r must not follow later edits
            self._q_now, self._q_prev = np.array(state.q, dtype=np.float64), c(state.q - h * state.qd, dtype=np.float64)
            self._qd_prev = np.array(state.qd, dtype=np.float64)
        if self._restart.size:  # members restarted alone (a vector env's autoreset), as above unless all start
            if not fresh:
                i, q, qd = self._restart, state.q[self._restart], state.qd[self._restart]
                self._q_now[i], self._q_prev[i], self._qd_prev[i] = q, q - h * qd, qd
            self._restart = self._restart[:0]
        cost = self.limit_cost(state, scale=h, metric=self.weight)
        q_next, qd_r, qdd_r, criterion, damping, *end = _geometric.resolve(
            state.buffer, state.layout.offsets(state.batch_size), *ref.rows(), self._q_now, self._q_prev,
            self._qd_prev, self.pinv.inverse_of(self.weight), self.weight,
            optional_rows(cost), h, self._central,
            self.pinv.threshold, self.pinv.max_damping, self.drive_args(True) if drive else None)
        q_r = self._q_now
        self._q_prev, self._q_now, self._qd_prev = self._q_now, q_next, qd_r
        return Resolution(q_r, qd_r, qdd_r, criterion, damping, True), tuple(end)  # by position: built every step
