"""The energy balance of a run, accumulated by the metrics sink (:class:`~.metrics.MetricsSink`).

Over simulation s's run of K steps (samples k = 0..K, h the timestep), with i_a the applied
currents, i_w the winding currents (MuJoCo's ``act``), R, L the windings' resistance and
inductance, D = joint damping + N^2 (rotor damping) the viscous friction per joint, M the mass
matrix with the rotors (armature) and P(q) = -sum_b m_b g . c_b the gravity potential::

    electrical_j     h sum_{k=1..K} u(k-1) . i_a(k)        eq 9's input power (the metrics' electrical energy)
    copper_loss_j    h sum_{k=1..K} sum_a R_a i_a(k)^2
    friction_loss_j  h sum_{k=1..K} qd(k)^T D qd(k)
    kinetic_j        1/2 qd^T M qd  at K  minus at 0        (eq 41, rotors included)
    potential_j      P(q(K)) - P(q(0))
    inductive_j      sum_a 1/2 L_a (i_w(K)^2 - i_w(0)^2)
    residual_j       electrical - (kinetic + potential + copper + friction + inductive)

**How MuJoCo 4 steps it** (``integrator="Euler"``, ``actearly``): step k holds u(k-1) and
integrates the winding current exactly over the step with the back-EMF K N qd frozen at the
step's start; the joint torque N K i_a(k) of the step uses the current at its end; the velocity
update is implicit in D ((M + h D) qdd = tau - bias - D qd), so the friction of the step acts
at its end velocity qd(k), and q advances with qd(k). Sample k's current and velocity are
therefore the ones that acted during step k-1, which is why every sum pairs them with u(k-1).

**The residual** is what this time discretisation leaves: each step's power terms are
evaluated at one end of the step while M, gravity and the back-EMF are frozen at the other,
which misses O(h^2) per step, O(h) over a run of fixed duration (first order, as the
integrator is). A term dropped from the balance leaves a residual that does not shrink with h.

**Saturation.** While a winding current lies beyond i_max the torque uses i_max, but the
winding keeps integrating eq 9 with the commanded voltage. Every term here uses the applied
current, so over such steps the balance stops closing: the residual then also holds the
energy a current-limited drive would have dissipated by lowering its voltage, and it is a
discretisation error only for runs with ``saturated_steps == 0``.

**Joint limits.** On a model with limited joints MuJoCo's limit constraint acts once a joint reaches
its range's end; its work (qfrc_constraint . qd) is no term of the balance, so the residual holds it
too: it is a discretisation error only for runs that also stay inside their ranges
(``limit_violated_steps == 0``).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from arm4dof.controllers.robot import Robot

from arm4dof.controllers.compiled import kernels

_energy = kernels("envs.core._energy")  # envs/core/_energy.pyx, compiled at install

__all__ = ["ENERGY_TERMS", "EnergyTerms", "potential_energy_j"]

#: Keys of a run's ``energy_balance`` [J], in order.
ENERGY_TERMS = ("electrical_j", "kinetic_j", "potential_j", "copper_loss_j", "friction_loss_j", "inductive_j",
                "residual_j")


def potential_energy_j(model: mujoco.MjModel, q_rad: NDArray) -> NDArray:
    """P(q) = -sum_b m_b g . c_b(q) for each row of ``q_rad`` ``(B, nq)`` [J] (c_b the bodies' centres of mass)."""
    data = mujoco.MjData(model)
    out = np.empty(len(q_rad))
    qpos, xipos, mass, gravity = data.qpos, data.xipos, model.body_mass, model.opt.gravity  # views, made once
    for s, q in enumerate(np.asarray(q_rad, dtype=float)):
        qpos[:] = q
        mujoco.mj_kinematics(model, data)
        out[s] = -float(mass @ (xipos @ gravity))
    return out


class EnergyTerms:
    """The per-sample part of the balance for B simulations: loss sums, start and end energies, q(0).

    Args:
        robot: The arm (R, L, i_max, the viscous damping, the model for P(q)).
        n_steps: K of each simulation ``(B,)``.
        timestep_s: h [s].
    """

    def __init__(self, robot: Robot, n_steps: NDArray, timestep_s: float) -> None:
        self.robot, self.n_steps, self.timestep_s = robot, n_steps, float(timestep_s)
        b = n_steps.size
        self.copper, self.friction = np.zeros(b), np.zeros(b)
        self.ke_start, self.ke_end, self.ind_start, self.ind_end = (np.full(b, np.nan) for _ in range(4))
        self.q_start = np.full((b, robot.nv), np.nan)
        # i_max, R, L and D, read once: the robot does not change during a rollout
        self._constants = tuple(np.ascontiguousarray(c, dtype=np.float64) for c in (
            robot.current_limit_a, robot.resistance_ohm, robot.inductance_h, robot.viscous_damping))

    def add(self, k: NDArray, diverged: NDArray, current_w: NDArray, q: NDArray, qd: NDArray, mass: NDArray) -> None:
        """Add one sample (``diverged`` the sink's flags of a divergence within each run; any layout, the
        kernel reads C-ordered copies)."""
        i_max, resistance, inductance, damping = self._constants
        k, diverged = np.ascontiguousarray(k, dtype=np.int64), np.ascontiguousarray(diverged, dtype=bool)
        current_w, q, qd, mass = (np.ascontiguousarray(a, dtype=np.float64) for a in (current_w, q, qd, mass))
        _energy.accumulate(k, self.n_steps, diverged, current_w, i_max, q, qd, mass, resistance, inductance, damping,
                           self.copper, self.friction, self.ke_start, self.ke_end, self.ind_start, self.ind_end,
                           self.q_start)

    def add_state(self, k: NDArray, diverged: NDArray, buffer: NDArray, at) -> None:
        """:meth:`add` with the currents, q, qd and M read from a state's buffer at the ``Offsets`` ``at``."""
        _energy.accumulate_state(k, self.n_steps, diverged, buffer, at, *self._constants, self.copper, self.friction,
                                 self.ke_start, self.ke_end, self.ind_start, self.ind_end, self.q_start)

    def balances(self, electrical_j: NDArray, q_final: NDArray, bad: NDArray) -> list[dict[str, Any]]:
        """One ``{term: J}`` dict of :data:`ENERGY_TERMS` per simulation; NaN where ``bad``."""
        h, model = self.timestep_s, self.robot.model
        pe = potential_energy_j(model, np.where(np.isfinite(q_final), q_final, 0.0)) - potential_energy_j(
            model, np.where(np.isfinite(self.q_start), self.q_start, 0.0))
        terms = {"electrical_j": electrical_j, "kinetic_j": self.ke_end - self.ke_start, "potential_j": pe,
                 "copper_loss_j": h * self.copper, "friction_loss_j": h * self.friction,
                 "inductive_j": self.ind_end - self.ind_start}
        terms["residual_j"] = electrical_j - sum(terms[t] for t in ENERGY_TERMS[1:-1])
        return [{t: float("nan") if bad[s] else float(terms[t][s]) for t in ENERGY_TERMS}
                for s in range(self.n_steps.size)]
