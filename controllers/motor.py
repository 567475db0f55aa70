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


def torque_to_voltage(robot: Robot, state: State, torque_nm: NDArray) -> MotorCommand:
    """Voltages for which the next ``mj_step`` applies ``torque_nm`` at the joints.

        u = R (tau / (N K) - (1 - E) i) / E + K N qd

    Args:
        robot: Motor constants and indices.
        state: The state the step starts from (joint velocity and current).
        torque_nm: Desired joint torques per dof [N m], ``(B, nv)``.

    Returns:
        The clipped voltages, the torque they will actually produce and saturation flags.
    """
    tau = check_finite("torque_nm", torque_nm)
    if tau.shape != state.qd.shape:
        raise ValueError(f"torque_nm must have shape {state.qd.shape}, got {tau.shape}")
    tau_act = tau[:, robot.act_dof]
    limit = robot.gear * robot.force_limit_nm
    tau_lim = np.clip(tau_act, -limit, limit)
    R, K, N, E = robot.resistance_ohm, robot.motorconst, robot.gear, robot.current_gain
    speed = N * state.qd[:, robot.act_dof]
    i_now = state.current_a
    u = R * (tau_lim / (N * K) - (1.0 - E) * i_now) / E + K * speed
    lo, hi = robot.ctrlrange_v[:, 0], robot.ctrlrange_v[:, 1]
    u_clip = np.clip(u, lo, hi)
    i_next = i_now + (u_clip / R - K * speed / R - i_now) * E
    applied = np.clip(N * K * i_next, -limit, limit)
    saturated = (u_clip != u) | (tau_lim != tau_act)
    return MotorCommand(voltage_v=u_clip, torque_nm=applied, saturated=saturated)
