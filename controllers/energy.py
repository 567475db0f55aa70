"""Energy/torque criterion, section 3.4, eqs 64-74, solved exactly.

    min_Q  1/2 Q^T W Q + |p^T Q|,   p_a = w_a qd^a                              (eq 64)
    s.t.   J M^-1 (Q - D) = xdd* - Jdot qd,   D = Gamma qd qd - Q^a             (eq 67)

The problem is convex but has a kink where p^T Q = 0. Its minimiser is one of:

    Q+ = argmin 1/2 Q^T W Q + p^T Q  (valid if p^T Q+ >= 0)
    Q- = argmin 1/2 Q^T W Q - p^T Q  (valid if p^T Q- <= 0)
    Q0 = argmin 1/2 Q^T W Q  s.t. also p^T Q = 0   (otherwise: the kink)

If Q+ is valid it is optimal, since |p^T Q| >= p^T Q everywhere and the two
agree at Q+ (likewise Q-). Each is an equality-constrained QP, solved with
the weighted pseudoinverse of A = J M^-1 (eq 73); no fixed-point iteration
on sgn() (eqs 70-72) is needed.

Minimum torque alone lets gravity drive self-motion in the null space (the arm
"falls" where that costs no torque). The option ``null_damping`` adds
``kappa/2 |qdd + k_n qd|^2_M``, with qdd = M^-1 (Q - D) (eq 74), i.e.

    W' = W + kappa M^-1,   c = kappa (k_n qd - M^-1 D)

which keeps the problem a convex QP of the same form; kappa = 0 is eq 64 as printed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .base import Controller, Resolution
from .errors import check_gain, check_weight
from .feedback import task_commands
from .linalg import cho_inverse, cholesky, half_quadratic, matvec
from .reference import Reference
from .robot import Robot
from .state import State
from .weights import weight_vector

__all__ = ["EnergyController", "solve_energy_qp"]


def solve_energy_qp(pinv, a: NDArray, b: NDArray, weight: NDArray, p: NDArray, c: NDArray | None = None):
    """Exact minimiser of ``1/2 Q^T W Q + c^T Q + |p^T Q|`` s.t. ``A Q = b``, batched.

    Returns:
        ``(Q, case, damping)`` with ``case`` 1 (Q+), -1 (Q-) or 0 (kink), per batch member.
    """
    c = np.zeros_like(p) if c is None else c
    system = pinv.prepare(a, weight)  # Q+ and Q- share A and W: one factorisation
    plus = system.solve(b, offset=c + p)
    minus = system.solve(b, offset=c - p)
    s_plus, s_minus = np.einsum("bn,bn->b", p, plus.x), np.einsum("bn,bn->b", p, minus.x)
    case = np.where(s_plus >= 0, 1, np.where(s_minus <= 0, -1, 0))
    q = np.where((case == 1)[:, None], plus.x, minus.x)
    damping = np.where(case == 1, plus.damping, minus.damping)
    kink = np.flatnonzero(case == 0)
    if kink.size:
        w = weight if weight.ndim == 2 else weight[kink]
        a_k = np.concatenate([a[kink], p[kink, None, :]], axis=1)
        b_k = np.concatenate([b[kink], np.zeros((kink.size, 1))], axis=1)
        sol = pinv.solve(a_k, w, b_k, offset=c[kink])
        q[kink], damping[kink] = sol.x, sol.damping
    return q, case, damping


class EnergyController(Controller):
    """Minimum weighted torque plus absolute mechanical power (eq 64), closed loop on the tip.

    Args:
        robot: The arm.
        weight: SPD W [1/(N m)^2], ``(n, n)``; default the identity.
        w: Power weights w_a of eq 64; default ones.
        kp: Task-space position gain [1/s^2].
        kd: Task-space velocity gain [1/s].
        regularisation: kappa, weight of the acceleration-energy term [kg m^2]; 0 disables it.
        null_damping: k_n, velocity damping inside that term [1/s].
        **kwargs: Damping options of :class:`~arm4dof.controllers.base.Controller`.

    Raises:
        ControllerInputError: Naming a bad W, ``w`` or gain.
    """

    name = "energy"

    def __init__(self, robot: Robot, *, weight: ArrayLike | None = None, w: ArrayLike | None = None,
                 kp: float = 900.0, kd: float = 60.0, regularisation: float = 1.0,
                 null_damping: float = 10.0, **kwargs) -> None:
        super().__init__(robot, **kwargs)
        self.weight = np.eye(robot.nv) if weight is None else check_weight("W", weight, robot.nv)
        self.w = weight_vector(robot.nv, w)
        self.kp, self.kd = check_gain("kp", kp), check_gain("kd", kd)
        self.kappa = check_gain("regularisation", regularisation)
        self.null_damping = check_gain("null_damping", null_damping)

    def options(self) -> dict[str, Any]:
        """:meth:`Controller.options` plus W as a list, ``w``, the gains, ``regularisation`` (kappa)
        and ``null_damping`` (k_n)."""
        return {**super().options(), "weight": self.weight.tolist(), "w": self.w.tolist(), "kp": self.kp,
                "kd": self.kd, "regularisation": self.kappa, "null_damping": self.null_damping}

    def resolve(self, state: State, ref: Reference) -> Resolution:
        """Solve eq 64 subject to eq 67 exactly; qdd from eq 74."""
        h = self.robot.model.opt.timestep
        _, xdd_cmd = task_commands(state, ref, h, kd=self.kd, kp=self.kp)
        mass = state.mass + h * np.diag(self.robot.implicit_damping)
        drift = state.bias_nm - state.passive_nm  # D of eq 67
        minv = cho_inverse(cholesky(mass))  # M^-1, symmetric
        a = state.jac @ minv  # J M^-1
        minv_drift = matvec(minv, drift)
        b = xdd_cmd - state.jac_dot_qd + matvec(state.jac, minv_drift)
        p = self.w * state.qd
        weight = self.weight + self.kappa * minv
        c = self.kappa * (self.null_damping * state.qd - minv_drift)
        torque, _, damping = solve_energy_qp(self.pinv, a, b, weight, p, c)
        qdd = matvec(minv, torque) - minv_drift  # eq 74
        criterion = half_quadratic(torque, self.weight) + np.abs(np.einsum("bn,bn->b", p, torque))
        return Resolution(q_rad=state.q, qd_rad_s=state.qd, qdd_rad_s2=qdd, criterion=criterion,
                          damping=damping, torque_nm=torque)
