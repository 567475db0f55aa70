"""Joint torque to DC-motor voltage: the inverse of MuJoCo's ``<dcmotor>`` (eqs 9-11).

MuJoCo's dcmotor with ``input="voltage"`` uses one constant K = sqrt(Kt Ke),
back-EMF at the motor speed N qd (eq 11) and, with inductance, integrates the
current exactly over the step and applies the new current in the same step::

    L di/dt = u - R i - K N qd                                   (eq 9)
    i+ = i + (u/R - K N qd / R - i) E,   E = 1 - exp(-h R / L)   (E = 1 when L = 0)
    joint torque = N K i+                                        (eqs 10-11)

Rotor inertia and viscous friction (eq 10) are the actuator's ``armature`` and
``damping``: MuJoCo adds N^2 I to the mass matrix and -N^2 B qd to the passive
forces, so the motor inversion only has to produce the current. Inverting::

    u = R (i* - (1 - E) i) / E + K N qd,   i* = tau / (N K)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import check_finite
from .robot import Robot
from .state import State

__all__ = ["MotorCommand", "torque_to_voltage"]


@dataclass(frozen=True)
class MotorCommand:
    """Voltages that realise a joint torque, per actuator, batched.

    Attributes:
        voltage_v: Terminal voltages, clipped to ``ctrlrange`` [V], ``(B, n_act)``.
        torque_nm: Joint torque the motors will apply with these voltages [N m], ``(B, n_act)``.
        saturated: True where the voltage was clipped or the torque exceeds the
            current limit, ``(B, n_act)``.
    """

    voltage_v: NDArray
    torque_nm: NDArray
    saturated: NDArray


def torque_to_voltage(robot: Robot, state: State, torque_nm: NDArray, *, check: bool = True) -> MotorCommand:
    """Voltages for which the next ``mj_step`` applies ``torque_nm`` at the joints.

        u = R (tau / (N K) - (1 - E) i) / E + K N qd

    Args:
        robot: Motor constants and indices.
        state: The state the step starts from (joint velocity and current).
        torque_nm: Desired joint torques per dof [N m], ``(B, nv)``.
        check: Check that the torque is finite and of the state's shape (False: a controller
            computed it from inputs it checked).

    Returns:
        The clipped voltages, the torque they will actually produce and saturation flags.
    """
    tau = torque_nm
    if check:
        tau = check_finite("torque_nm", torque_nm)
        if tau.shape != state.qd.shape:
            raise ValueError(f"torque_nm must have shape {state.qd.shape}, got {tau.shape}")
    in_order = robot.act_in_dof_order  # actuator a drives dof a: no gathers
    tau_act = tau if in_order else tau[:, robot.act_dof]
    c = robot.tiled_constants(tau.shape[0])  # (B, n_act) constants: numpy's fast loops
    limit, neg_limit = c["limit"], c["neg_limit"]
    tau_lim = np.minimum(np.maximum(tau_act, neg_limit), limit)  # np.clip, without its overhead
    i_now = state.current_a
    # Back-EMF K N qd; u = R/(N K E) tau - R (1 - E)/E i + K N qd; i+ = (1 - E) i + E/R (u - K N qd).
    emf = c["KN"] * (state.qd if in_order else state.qd[:, robot.act_dof])
    u = c["R_over_NKE"] * tau_lim
    u -= c["R_one_minus_E_over_E"] * i_now
    u += emf
    u_clip = np.minimum(np.maximum(u, c["lo"]), c["hi"])
    i_next = np.subtract(u_clip, emf, out=emf)
    i_next *= c["E_over_R"]
    i_next += c["one_minus_E"] * i_now
    applied = np.minimum(np.maximum(c["NK"] * i_next, neg_limit), limit)
    saturated = u_clip != u
    saturated |= tau_lim != tau_act
    return MotorCommand(voltage_v=u_clip, torque_nm=applied, saturated=saturated)
