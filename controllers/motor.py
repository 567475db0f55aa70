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
from .jit import kernel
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
    qd_act = state.qd if in_order else state.qd[:, robot.act_dof]
    voltage, applied, saturated = _invert_motors(tau_act, qd_act, state.current_a, robot.motor_constants)
    return MotorCommand(voltage_v=voltage, torque_nm=applied, saturated=saturated)


@kernel
def _invert_motors(tau, qd, current, consts):
    """Voltages, applied torques and saturation flags for joint torques ``tau`` ``(B, n_act)``.

    ``consts`` rows (per actuator, see :attr:`Robot.motor_constants`): torque limit N K i_max,
    R / (N K E), R (1 - E) / E, K N, E / R, 1 - E, N K, voltage low and high.
    """
    b, n = tau.shape
    voltage, applied = np.empty((b, n)), np.empty((b, n))
    saturated = np.empty((b, n), dtype=np.bool_)
    for s in range(b):
        for a in range(n):
            limit = consts[0, a]
            tau_lim = min(max(tau[s, a], -limit), limit)
            emf = consts[3, a] * qd[s, a]  # back-EMF K N qd
            u = consts[1, a] * tau_lim - consts[2, a] * current[s, a] + emf
            u_clip = min(max(u, consts[7, a]), consts[8, a])
            i_next = (u_clip - emf) * consts[4, a] + consts[5, a] * current[s, a]
            applied[s, a] = min(max(consts[6, a] * i_next, -limit), limit)
            voltage[s, a] = u_clip
            saturated[s, a] = u_clip != u or tau_lim != tau[s, a]
    return voltage, applied, saturated
