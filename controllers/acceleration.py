"""Acceleration-level synergy criterion, section 3.3, eqs 54-63, with null-space damping.

    I = 1/2 ((sum_a w_a qdd^a)^2 + qdd^T S qdd) = 1/2 qdd^T W qdd                  (eq 55)
    qdd = J_W^PI (xdd* - Jdot qd) - (I - J_W^PI J) k_n qd                          (eq 63 + damping)
    xdd* = xdd_ref + k_d (xd_ref - xd) + k_p (x_ref - x)

Eq 63 alone leaves self-motion in the null space undamped (NOTES.md); the
``-(I - J+ J) k_n qd`` term is the minimiser of ``1/2 (qdd + k_n qd)^T W (qdd + k_n qd)``
under the same constraint, so it damps the self-motion and nothing else. On a model with limited
joints the cost also holds the barrier's c = g W dP/dq (:mod:`~arm4dof.controllers.limits`,
g = ``limit_gain`` [1/s^2]): the null-space acceleration -(I - J_W^PI J) g dP/dq away from the limits,
damped by k_n.
"""

from __future__ import annotations

from typing import Any

from numpy.typing import ArrayLike

from .base import Controller, Resolution
from .compiled import kernels, optional_rows
from .errors import check_gain
from .limits import ACCELERATION_LIMIT_GAIN_PER_S2
from .reference import Reference
from .robot import Robot
from .state import State
from .weights import synergy_matrix, weight_vector

_acceleration = kernels("controllers._acceleration")  # controllers/_acceleration.pyx, compiled at install

__all__ = ["AccelerationController"]


class AccelerationController(Controller):
    """Minimum synergy-weighted joint acceleration (eq 55), closed loop on the tip.

    Args:
        robot: The arm.
        weights: ``"model"`` (default), ``"paper"`` or an explicit SPD W, as for velocity.
        w: Synergy weights w_a; default ones.
        kp: Task-space position gain [1/s^2].
        kd: Task-space velocity gain [1/s].
        null_damping: Null-space velocity damping k_n [1/s]; 0 gives eq 63 as printed.
        limit_gain: The barrier's gain [1/s^2] (:mod:`~arm4dof.controllers.limits`).
        **kwargs: Passed to :class:`~arm4dof.controllers.base.Controller`.

    Raises:
        ControllerInputError: Naming a bad weight, ``w`` or gain.
    """

    name = "acceleration"
    ENDS_STEP = True
    LIMIT_GAIN = ACCELERATION_LIMIT_GAIN_PER_S2

    def __init__(self, robot: Robot, *, weights: str | ArrayLike = "model", w: ArrayLike | None = None,
                 kp: float = 900.0, kd: float = 60.0, null_damping: float = 10.0,
                 limit_gain: float | None = ACCELERATION_LIMIT_GAIN_PER_S2, **kwargs) -> None:
        super().__init__(robot, limit_gain=limit_gain, **kwargs)
        self.w = weight_vector(robot.nv, w)
        self.weight = synergy_matrix(robot, weights=weights, w=self.w)
        self.weights = weights if isinstance(weights, str) else self.weight.tolist()
        self.kp, self.kd = check_gain("kp", kp), check_gain("kd", kd)
        self.null_damping = check_gain("null_damping", null_damping)

    def options(self) -> dict[str, Any]:
        """:meth:`Controller.options` plus ``weights`` (the name, or W as a list), ``w``, the gains
        and ``null_damping``."""
        return {**super().options(), "weights": self.weights, "w": self.w.tolist(), "kp": self.kp,
                "kd": self.kd, "null_damping": self.null_damping}

    def resolve(self, state: State, ref: Reference) -> Resolution:
        """Resolve qdd by eq 63 plus null-space damping, in one compiled pass (``controllers/_acceleration.pyx``)."""
        return self._resolve(state, ref)[0]

    def _resolve(self, state: State, ref: Reference, drive: bool = False) -> tuple[Resolution, tuple]:
        """:meth:`resolve`, and with ``drive`` the end of the step from the same call (``ENDS_STEP``)."""
        cost = self.limit_cost(state, metric=self.weight)
        qdd, criterion, damping, *end = _acceleration.resolve(
            state.buffer, state.layout.offsets(state.batch_size), *ref.rows(), self.pinv.inverse_of(self.weight),
            self.weight, optional_rows(cost), 0.5 * self.robot.timestep_s,
            self.kd, self.kp, self.null_damping, self.pinv.threshold, self.pinv.max_damping,
            self.drive_args(False) if drive else None)
        return Resolution(state.q, state.qd, qdd, criterion, damping), tuple(end)  # by position: built every step
