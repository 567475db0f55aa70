"""Velocity-level synergy criterion, section 3.2, eqs 39-53.

    I = 1/2 ((sum_a w_a qd^a)^2 + qd^T S qd) = 1/2 qd^T W qd,  W = w w^T + S     (eqs 42, 48)
    qd_r = J_W^PI xd*,  xd* = xd_ref + k_x (x_ref - x)                            (eq 50)
    qdd_r = d/dt qd_r = J_W^PI (xdd* - Jdot qd_r) + (I - J_W^PI J) W^-1 Jdot^T (J W^-1 J^T)^-1 xd*
                                                                                  (eq 52)
    Q_u from eq 53 with qdd* = qdd_r + k_v (qd_r - qd)

Eq 52 as printed (via Appendix A) keeps only the first term: its second term
carries ``I - J J_W^PI``, which is zero for a full-rank J. The exact derivative
of ``J_W^PI xd*`` adds the null-space term above, which this controller keeps.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .base import Controller, Reference, Resolution, check_gain
from .linalg import matvec
from .robot import Robot
from .state import State
from .weights import synergy_matrix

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
        **kwargs: Passed to :class:`~controllers.base.Controller`.
    """

    name = "velocity"

    def __init__(self, robot: Robot, *, weights: str | ArrayLike = "model", w: ArrayLike | None = None,
                 kx: float = 50.0, kv: float = 60.0, **kwargs) -> None:
        super().__init__(robot, kv=kv, **kwargs)
        self.weight = synergy_matrix(robot, weights=weights, w=w)
        self.kx = check_gain("kx", kx)

    def resolve(self, state: State, ref: Reference) -> Resolution:
        """Resolve qd_r by eq 50 and its exact time derivative (eq 52)."""
        xd_ref = ref.lagged_velocity(self.robot.model.opt.timestep)
        xd_cmd = xd_ref + self.kx * (ref.x_m - state.tip_m)
        xdd_cmd = ref.xdd_m_s2 + self.kx * (xd_ref - state.tip_velocity_m_s)
        system = self.pinv.prepare(state.jac, self.weight, check=False)  # one factorisation, two solves
        vel = system.solve(xd_cmd, check=False)
        qd_r = vel.x
        # offset c = -Jdot^T lambda adds the null-space term (I - J+ J) W^-1 Jdot^T lambda.
        acc = system.solve(xdd_cmd - matvec(state.jac_dot, qd_r),
                           offset=-np.einsum("bmn,bm->bn", state.jac_dot, vel.multiplier), check=False)
        criterion = 0.5 * np.einsum("bi,bi->b", qd_r @ self.weight, qd_r)
        return Resolution(q_rad=state.q, qd_rad_s=qd_r, qdd_rad_s2=acc.x, criterion=criterion,
                          damping=vel.damping, track_joint=True)
