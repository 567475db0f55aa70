"""Energy/torque criterion, section 3.4, eqs 64-74, solved exactly.

    min_Q  1/2 Q^T W Q + |p^T Q|,   p_a = w_a qd^a                              (eq 64)
    s.t.   J M^-1 (Q - D) = xdd* - Jdot qd,   D = Gamma qd qd - Q^a             (eq 67)

The problem is convex but has a kink where p^T Q = 0. Its minimiser is one of:

    Q+ = argmin 1/2 Q^T W Q + p^T Q  (valid if p^T Q+ >= 0)
    Q- = argmin 1/2 Q^T W Q - p^T Q  (valid if p^T Q- <= 0)
    Q0 = argmin 1/2 Q^T W Q  s.t. also p^T Q = 0   (otherwise: the kink)

If Q+ is valid it is optimal, since |p^T Q| >= p^T Q everywhere and the two
agree at Q+ (likewise Q-). Each is an equality-constrained QP, solved with
the weighted pseudoinverse of A = J M^-1 (eq 73): ``solver="exact"``, the default. Q+ and Q- share
one factorisation of A and W; the kink is the same solve with the row p^T Q = 0 added (m = 4). Near a
singular A (or [A; p^T]) the solve is damped by the rule of :mod:`~arm4dof.controllers.pseudoinverse`.
The whole step, the QP's build from the state's buffer, the three cases, eq 74 and eq 64's value, is one
compiled pass over the batch (``controllers/_energy.pyx``), and :func:`solve_energy_qp` runs its solver.

``solver="sgn"`` is the paper's own route: the stationarity condition (eq 70) with
sigma = sgn(p^T Q) held fixed gives Q in closed form (eqs 71-72, the Q+ or Q- above),
and the iteration sigma_k+1 = sgn(p^T Q(sigma_k)) from sigma_0 = sgn(p^T Q(0)) looks
for a sigma that reproduces itself. Eq 70 as printed writes the term elementwise,
sgn(qd^a) sgn(Q^a) qd^a, which is the gradient of sum_a |qd^a Q^a|, not of eq 64; the
iteration here uses eq 64's own gradient, sigma p. With sigma in {-1, 0, 1} it ends in
at most three solves: at a fixed point (the exact minimiser), or in a cycle between +1
and -1 at the kink, where no sigma is self-consistent; there it takes the iterate of
lower eq 64 cost and counts the cycle (:attr:`EnergyController.sgn_cycles`).

Minimum torque alone lets gravity drive self-motion in the null space (the arm
"falls" where that costs no torque). The option ``null_damping`` adds
``kappa/2 |qdd + k_n qd|^2_M``, with qdd = M^-1 (Q - D) (eq 74), i.e.

    W' = W + kappa M^-1,   c = kappa (k_n qd - M^-1 D)

which keeps the problem a convex QP of the same form; kappa = 0 is eq 64 as printed. On a model
with limited joints c also holds the barrier's g diag(W' M) dP/dq (:mod:`~arm4dof.controllers.limits`,
g = ``limit_gain`` [1/s^2], W' M = W M + kappa I, the QP's weight in joint accelerations qdd = M^-1 (Q - D)):
a null-space acceleration of about g dP/dq away from the limits, whatever W and the rotors' inertia are.
Two names: ``energy`` is eq 64 as printed (kappa = 0); ``energy_regularised`` is
the same criterion with kappa = 1 kg m^2 and k_n = 10 1/s by default.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .base import Controller, Resolution
from .compiled import as_c_float64, kernels, optional_rows
from .errors import ControllerInputError, check_gain, check_weight
from .limits import ACCELERATION_LIMIT_GAIN_PER_S2
from .linalg import half_quadratic, matvec
from .reference import Reference
from .robot import Robot
from .state import State
from .weights import weight_vector

_energy = kernels("controllers._energy")  # controllers/_energy.pyx, compiled at install

__all__ = ["SOLVERS", "EnergyController", "EnergyProblem", "RegularisedEnergyController", "eq64_cost",
           "solve_energy_qp", "solve_energy_sgn"]

#: Ways to solve eq 64: the exact three-case QP, or the paper's sgn fixed point (eqs 70-72).
SOLVERS = ("exact", "sgn")


def eq64_cost(torque_nm: NDArray, weight: NDArray, p: NDArray) -> NDArray:
    """Eq 64: 1/2 Q^T W Q + |p^T Q| per batch member, ``(B,)`` (``(B, n)`` Q and p, one ``(n, n)`` W)."""
    return _energy.eq64_cost(as_c_float64(torque_nm), as_c_float64(weight), as_c_float64(p))


def solve_energy_qp(pinv, a: NDArray, b: NDArray, weight: NDArray, p: NDArray, c: NDArray | None = None):
    """Exact minimiser of ``1/2 Q^T W Q + c^T Q + |p^T Q|`` s.t. ``A Q = b``, batched (module docstring).

    The compiled member solver of the control step (``controllers/_energy.pyx``): Q+ and Q- on one
    factorisation of A and W (``pinv``'s threshold and damping), the kink as the same solve with the row
    p^T Q = 0 added. A ``(B, m, n)``, b ``(B, m)``, W ``(n, n)`` or ``(B, n, n)``, p and c ``(B, n)``.

    Returns:
        ``(Q, case, damping)`` with ``case`` 1 (Q+), -1 (Q-) or 0 (kink), per batch member.

    Raises:
        ControllerInputError: If W (a member's) is not positive definite.
    """
    c = np.zeros_like(p) if c is None else c
    q, case, damping, not_spd = _energy.solve_qp(as_c_float64(a), as_c_float64(b), as_c_float64(weight),
                                                 as_c_float64(p), as_c_float64(c), pinv.threshold, pinv.max_damping)
    if not_spd.any():
        raise ControllerInputError(f"W must be positive definite (not for member {int(np.argmax(not_spd))})")
    return q, case, damping


@dataclass(frozen=True)
class EnergyProblem:
    """One step's QP, batched: minimise 1/2 Q^T W Q + c^T Q + |p^T Q| s.t. A Q = b (eqs 64, 67),
    with A = J M^-1, p = w qd, and, for eq 74, M^-1 and M^-1 D."""

    a: NDArray
    b: NDArray
    weight: NDArray
    p: NDArray
    c: NDArray
    minv: NDArray
    minv_drift: NDArray


def _objective(q: NDArray, weight: NDArray, p: NDArray, c: NDArray) -> NDArray:
    """1/2 Q^T W Q + c^T Q + |p^T Q|, W ``(n, n)`` or ``(B, n, n)``."""
    quad = half_quadratic(q, weight) if weight.ndim == 2 else 0.5 * np.einsum("bi,bij,bj->b", q, weight, q)
    return quad + np.einsum("bn,bn->b", c, q) + np.abs(np.einsum("bn,bn->b", p, q))


def solve_energy_sgn(pinv, a: NDArray, b: NDArray, weight: NDArray, p: NDArray, c: NDArray, max_iter: int = 8):
    """The sgn fixed point of eqs 70-72 (module docstring), batched.

    Q_k = Q(sigma_k-1) by eq 72, sigma_k = sgn(p^T Q_k), until sigma repeats itself (a fixed
    point: Q_k) or an earlier value (a cycle: the one of Q_k, Q_k-1 of lower objective
    1/2 Q^T W Q + c^T Q + |p^T Q|, eq 64 when c = 0).

    Returns:
        ``(Q, iterations, cycled, damping)``: the torque, the solves after Q(0) each member took,
        whether it ended in a cycle, and the damping of its chosen solve.
    """
    system, rows = pinv.prepare(a, weight), np.arange(len(b))
    first = system.solve(b, offset=c)
    q, damping = first.x, first.damping
    sigma = np.sign(np.einsum("bn,bn->b", p, q)).astype(int)
    seen = np.zeros((len(b), 3), dtype=bool)
    seen[rows, sigma + 1] = True
    iterations, cycled = np.zeros(len(b), dtype=int), np.zeros(len(b), dtype=bool)
    running = sigma != 0  # sgn(p^T Q(0)) = 0: Q(0) already minimises eq 64
    for _ in range(max_iter):
        if not running.any():
            break
        sol = system.solve(b, offset=c + sigma[:, None] * p)
        nxt = np.sign(np.einsum("bn,bn->b", p, sol.x)).astype(int)
        iterations += running
        loop = running & (nxt != sigma) & seen[rows, nxt + 1]
        keep_old = loop & (_objective(q, weight, p, c) <= _objective(sol.x, weight, p, c))
        take = running & ~keep_old
        q, damping = np.where(take[:, None], sol.x, q), np.where(take, sol.damping, damping)
        cycled |= loop
        running &= (nxt != sigma) & ~loop
        seen[rows, nxt + 1] = True
        sigma = nxt
    return q, iterations, cycled, damping


class EnergyController(Controller):
    """Minimum weighted torque plus absolute mechanical power (eq 64), closed loop on the tip.

    Args:
        robot: The arm.
        weight: SPD W [1/(N m)^2], ``(n, n)``; default the identity.
        w: Power weights w_a of eq 64; default ones.
        kp: Task-space position gain [1/s^2].
        kd: Task-space velocity gain [1/s].
        regularisation: kappa, weight of the acceleration-energy term [kg m^2]; 0 (the default
            here) is eq 64 as printed.
        null_damping: k_n, velocity damping inside that term [1/s] (no effect when kappa = 0).
        solver: ``"exact"`` (the three-case QP) or ``"sgn"`` (the paper's fixed point, eqs 70-72);
            with ``"sgn"`` the counts :attr:`sgn_iterations` and :attr:`sgn_cycles` grow each step.
        limit_gain: The barrier's gain [1/s^2] (:mod:`~arm4dof.controllers.limits`).
        **kwargs: Damping options of :class:`~arm4dof.controllers.base.Controller`.

    Raises:
        ControllerInputError: Naming a bad W, ``w``, gain or solver.
    """

    name = "energy"
    ENDS_STEP = True
    LIMIT_GAIN = ACCELERATION_LIMIT_GAIN_PER_S2

    def __init__(self, robot: Robot, *, weight: ArrayLike | None = None, w: ArrayLike | None = None,
                 kp: float = 900.0, kd: float = 60.0, regularisation: float = 0.0,
                 null_damping: float = 10.0, solver: str = "exact",
                 limit_gain: float | None = ACCELERATION_LIMIT_GAIN_PER_S2, **kwargs) -> None:
        super().__init__(robot, limit_gain=limit_gain, **kwargs)
        self.solver = solver  # checked, and ENDS_STEP set, by the property
        #: Solves after Q(0), summed over members and steps, and the (member, step)s that cycled (``"sgn"``).
        self.sgn_iterations, self.sgn_cycles, self.sgn_steps = 0, 0, 0
        self.weight = as_c_float64(np.eye(robot.nv) if weight is None else check_weight("W", weight, robot.nv))
        self.w = as_c_float64(weight_vector(robot.nv, w))
        self.kp, self.kd = check_gain("kp", kp), check_gain("kd", kd)
        self.kappa = check_gain("regularisation", regularisation)
        self.null_damping = check_gain("null_damping", null_damping)
        self._half_h = 0.5 * robot.timestep_s  # [s]

    @property
    def solver(self) -> str:
        """``"exact"`` or ``"sgn"``: the solve each step runs (settable; raises ControllerInputError on another)."""
        return self._solver

    @solver.setter
    def solver(self, value: str) -> None:
        if not isinstance(value, str) or value not in SOLVERS:  # an array would compare elementwise
            raise ControllerInputError(f"solver must be one of {list(SOLVERS)}, got {value!r}")
        self._solver = value
        # the exact solve ends the step in its kernel; the paper's fixed point does not
        self.ENDS_STEP = type(self).ENDS_STEP and value == "exact"

    def options(self) -> dict[str, Any]:
        """:meth:`Controller.options` plus W as a list, ``w``, the gains, ``regularisation`` (kappa)
        and ``null_damping`` (k_n)."""
        return {**super().options(), "weight": self.weight.tolist(), "w": self.w.tolist(), "kp": self.kp,
                "kd": self.kd, "regularisation": self.kappa, "null_damping": self.null_damping,
                "solver": self.solver}

    def _step_args(self, state: State, ref: Reference) -> tuple:
        """The compiled step's arguments for this state and its ``(B, 3)`` reference (the barrier's cost
        g diag(W' M) dP/dq computed here, on a limited model only)."""
        def metric() -> NDArray:  # W' M' = W M' + kappa I with M' = M + h D, built on a limited model only
            return self.weight @ (state.mass + np.diag(self.robot.h_damping)) + self.kappa * np.eye(self.robot.nv)

        limit = self.limit_cost(state, metric=metric)
        return (state.buffer, state.layout.offsets(state.batch_size), state.batch_size, self.robot.h_damping,
                *ref.rows(), self._half_h, self.kd, self.kp, self.weight, self.w, self.kappa, self.null_damping,
                optional_rows(limit))

    def problem(self, state: State, ref: Reference) -> EnergyProblem:
        """The QP of this step: eq 64 (with kappa's term) subject to eq 67, as :class:`EnergyProblem`, built by
        the compiled kernel that :meth:`resolve` solves it in."""
        a, b, weight, p, c, minv, minv_drift = _energy.problem(*self._step_args(state, ref.broadcast(state.batch_size)))
        return EnergyProblem(a=a, b=b, weight=weight, p=p, c=c, minv=minv, minv_drift=minv_drift)

    def resolve(self, state: State, ref: Reference) -> Resolution:
        """Solve eq 64 subject to eq 67 with :attr:`solver`; qdd from eq 74.

        ``"exact"``: one compiled pass over the batch (build, three-case solve, eq 74, eq 64's value).
        ``"sgn"``: the same compiled build, then :func:`solve_energy_sgn` (numpy, for comparison).
        """
        if self.solver == "sgn":
            return self._resolve_sgn(state, ref)
        return self._resolve(state, ref)[0]

    def _resolve(self, state: State, ref: Reference, drive: bool = False) -> tuple[Resolution, tuple]:
        """:meth:`resolve` with ``"exact"``, and with ``drive`` the end of the step from the same call
        (``ENDS_STEP``)."""
        torque, qdd, criterion, damping, _, *end = _energy.step(
            *self._step_args(state, ref), self.pinv.threshold, self.pinv.max_damping,
            self.drive_args(False) if drive else None)
        return Resolution(state.q, state.qd, qdd, criterion, damping, False, torque), tuple(end)  # by position

    def _resolve_sgn(self, state: State, ref: Reference) -> Resolution:
        """:meth:`resolve` with the paper's fixed point (eqs 70-72), counting its solves and cycles."""
        qp = self.problem(state, ref)
        torque, iterations, cycled, damping = solve_energy_sgn(self.pinv, qp.a, qp.b, qp.weight, qp.p, qp.c)
        self.sgn_iterations += int(iterations.sum())
        self.sgn_cycles += int(cycled.sum())
        self.sgn_steps += len(qp.b)
        qdd = matvec(qp.minv, torque) - qp.minv_drift  # eq 74
        return Resolution(q_rad=state.q, qd_rad_s=state.qd, qdd_rad_s2=qdd,
                          criterion=eq64_cost(torque, self.weight, qp.p), damping=damping, torque_nm=torque)


class RegularisedEnergyController(EnergyController):
    """Eq 64 plus kappa/2 |qdd + k_n qd|^2_M (module docstring), with kappa = 1 kg m^2 and
    k_n = 10 1/s unless given: the arm's null-space self-motion is damped, at the price of a
    torque above eq 64's optimum. Its ``criterion`` is still eq 64's value, for comparison."""

    name = "energy_regularised"
    #: kappa [kg m^2] and k_n [1/s] unless given.
    DEFAULTS = {"regularisation": 1.0, "null_damping": 10.0}

    def __init__(self, robot: Robot, **kwargs) -> None:
        super().__init__(robot, **{**self.DEFAULTS, **kwargs})


#: The compiled step's barrier cost on a model without limited joints: no rows, none.

# Every option of EnergyController, with this name's defaults: what a campaign may sweep and record.
RegularisedEnergyController.__init__.__signature__ = inspect.signature(EnergyController.__init__).replace(
    parameters=[p.replace(default=RegularisedEnergyController.DEFAULTS.get(p.name, p.default))
                for p in inspect.signature(EnergyController.__init__).parameters.values()])

