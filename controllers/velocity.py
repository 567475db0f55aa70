"""Velocity-level synergy criterion, section 3.2, eqs 39-53.

    I = 1/2 ((sum_a w_a qd^a)^2 + qd^T S qd) = 1/2 qd^T W qd,  W = w w^T + S     (eqs 42, 48)
    qd_r = J_W^PI xd*,  xd* = xd_ref + k_x (x_ref - x)                            (eq 50)
    qdd_r = d/dt qd_r = J_W^PI (xdd* - Jdot qd_r) + (I - J_W^PI J) W^-1 Jdot^T (J W^-1 J^T)^-1 xd*
                                                                                  (eq 52)
    Q_u from eq 53 with qdd* = qdd_r + k_v (qd_r - qd)

On a model with limited joints the first solve gets the barrier's cost c = g
W dP/dq (:mod:`~arm4dof.controllers.limits`, g = ``limit_gain`` [1/s]): qd_r gains the null-space
velocity -(I - J_W^PI J) g dP/dq, which the joint velocity loop (k_v) tracks; eq 52's derivative
leaves that term out.

Eq 52 as printed (via Appendix A) keeps only the first term: its second term
carries ``I - J J_W^PI``, which is zero for a full-rank J. The exact derivative
of ``J_W^PI xd*`` adds the null-space term above, which this controller keeps.
"""

from __future__ import annotations

from typing import Any

from numpy.typing import ArrayLike

from .compiled import kernels, optional_rows
from .base import Controller, Resolution
from .errors import check_gain
from .reference import Reference
from .robot import Robot
from .state import State
from .weights import synergy_matrix, weight_vector

_velocity = kernels("controllers._velocity")  # controllers/_velocity.pyx, compiled at install

__all__ = ["VelocityController"]


class VelocityController(Controller):
    """Minimum synergy-weighted joint velocity (eq 42), closed loop on the tip.

    Args:
        robot: The arm.
        weights: ``"model"`` (S = diag of the model's M(q0) without rotors, default),
            ``"paper"`` (eq 96 as printed), or an explicit SPD W of shape ``(n, n)``.
        w: Synergy weights w_a of eq 42; default ones.
        kx: Task-space position feedback gain [1/s].
        kv: Joint velocity tracking gain [1/s].
        **kwargs: Passed to :class:`~arm4dof.controllers.base.Controller`.

    Raises:
        ControllerInputError: Naming a bad weight, ``w`` or gain.
    """

    name = "velocity"
    ENDS_STEP = True

    def __init__(self, robot: Robot, *, weights: str | ArrayLike = "model", w: ArrayLike | None = None,
                 kx: float = 50.0, kv: float = 60.0, **kwargs) -> None:
        super().__init__(robot, kv=kv, **kwargs)
        self.w = weight_vector(robot.nv, w)
        self.weight = synergy_matrix(robot, weights=weights, w=self.w)
        self.weights = weights if isinstance(weights, str) else self.weight.tolist()
        self.kx = check_gain("kx", kx)

    def options(self) -> dict[str, Any]:
        """:meth:`Controller.options` plus ``weights`` (the name, or W as a list), ``w`` and ``kx``."""
        return {**super().options(), "weights": self.weights, "w": self.w.tolist(), "kx": self.kx}

    def resolve(self, state: State, ref: Reference) -> Resolution:
        """Resolve qd_r by eq 50 and its exact time derivative (eq 52), in one compiled pass
        (``controllers/_velocity.pyx``)."""
        return self._resolve(state, ref)[0]

    def _resolve(self, state: State, ref: Reference, drive: bool = False) -> tuple[Resolution, tuple]:
        """:meth:`resolve`, and with ``drive`` the end of the step from the same call (``ENDS_STEP``)."""
        cost = self.limit_cost(state, metric=self.weight)
        qd_r, qdd_r, criterion, damping, *end = _velocity.resolve(
            state.buffer, state.layout.offsets(state.batch_size), *ref.rows(), self.pinv.inverse_of(self.weight),
            self.weight, optional_rows(cost), 0.5 * self.robot.timestep_s,
            self.kx, self.pinv.threshold, self.pinv.max_damping, self.drive_args(True) if drive else None)
        return Resolution(state.q, qd_r, qdd_r, criterion, damping, True), tuple(end)  # by position: built every step
