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

from .jit import kernel
from .robot import Robot
from .state import State

__all__ = ["MotorCommand", "torque_to_voltage", "voltage_to_torque"]


@dataclass(slots=True)  # built every step: a slotted record, read-only by convention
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

    The torque is clipped to the current limit first and the voltage to ``ctrlrange``; the
    returned torque is the one the clipped voltage produces.

    Args:
        robot: Motor constants and indices.
        state: The state the step starts from (joint velocity and current).
        torque_nm: Desired joint torques per dof [N m], finite, ``(B, nv)`` like ``state.qd``
            (not checked: a controller computes it from a checked state).

    Returns:
        The clipped voltages, the torque they will actually produce and saturation flags.
    """
    at = state.layout.offsets(state.batch_size)
    voltage, applied, saturated = _invert_motors(torque_nm, state.buffer, at.qd, at.current_a, robot.act_dof,
                                                 robot.motor_constants)
    return MotorCommand(voltage_v=voltage, torque_nm=applied, saturated=saturated)


@kernel
def _invert_motors(tau_dof, buffer, qd_at, current_at, act_dof, motors):
    """Voltages, applied torques and saturation flags ``(B, n_act)`` for joint torques ``tau_dof`` ``(B, nv)``.

    The joint speeds and currents are read from a state buffer (fields starting at ``qd_at`` and
    ``current_at``); motor a drives dof ``act_dof[a]``, and ``motors`` holds the robot's
    :data:`~arm4dof.controllers.robot.MotorConstants` records.
    """
    b, nv, n = tau_dof.shape[0], tau_dof.shape[1], act_dof.shape[0]
    voltage, applied = np.empty((b, n)), np.empty((b, n))
    saturated = np.empty((b, n), dtype=np.bool_)
    for s in range(b):
        for a in range(n):
            tau, qd, current = tau_dof[s, act_dof[a]], buffer[qd_at + s * nv + act_dof[a]], buffer[current_at + s * n + a]
            limit = motors[a].torque_limit_nm
            tau_lim = min(max(tau, -limit), limit)
            emf = motors[a].emf_v_per_rad_s * qd  # back-EMF K N qd (eq 11)
            u = motors[a].volts_per_nm * tau_lim - motors[a].carry_ohm * current + emf
            voltage[s, a], applied[s, a], u_clipped, _ = _apply(u, qd, current, motors, a)
            saturated[s, a] = u_clipped or tau_lim != tau
    return voltage, applied, saturated


def voltage_to_torque(robot: Robot, state: State, voltage_v: NDArray) -> MotorCommand:
    """The joint torque the next step applies for terminal voltages ``voltage_v`` ``(B, n_act)`` (eqs 9-11).

        u' = clip(u, ctrlrange),   i+ = E/R (u' - K N qd) + (1 - E) i,   tau = clip(N K i+, +-N K i_max)

    the same forward model that :func:`torque_to_voltage` inverts; ``saturated`` marks a clipped
    voltage or torque.
    """
    at = state.layout.offsets(state.batch_size)
    voltage, applied, saturated = _forward_motors(voltage_v, state.buffer, at.qd, at.current_a, robot.nv,
                                                  robot.act_dof, robot.motor_constants)
    return MotorCommand(voltage_v=voltage, torque_nm=applied, saturated=saturated)


@kernel
def _forward_motors(u, buffer, qd_at, current_at, nv, act_dof, motors):
    """Clipped voltages, applied torques and saturation flags for voltages ``u`` ``(B, n_act)``, the joint
    speeds and currents read from a state buffer as in :func:`_invert_motors`."""
    b, n = u.shape
    voltage, applied = np.empty((b, n)), np.empty((b, n))
    saturated = np.empty((b, n), dtype=np.bool_)
    for s in range(b):
        for a in range(n):
            qd, current = buffer[qd_at + s * nv + act_dof[a]], buffer[current_at + s * n + a]
            voltage[s, a], applied[s, a], u_clipped, tau_clipped = _apply(u[s, a], qd, current, motors, a)
            saturated[s, a] = u_clipped or tau_clipped
    return voltage, applied, saturated


@kernel
def _apply(u, qd, current, motors, a):
    """One motor's step for voltage ``u`` at joint speed ``qd`` and current ``i``: the clipped voltage, the
    joint torque it applies, and whether the voltage or the torque was clipped."""
    limit = motors[a].torque_limit_nm
    u_clip = min(max(u, motors[a].voltage_low_v), motors[a].voltage_high_v)
    emf = motors[a].emf_v_per_rad_s * qd  # back-EMF K N qd (eq 11)
    i_next = (u_clip - emf) * motors[a].amps_per_volt + motors[a].current_kept * current
    tau = motors[a].nm_per_amp * i_next
    applied = min(max(tau, -limit), limit)
    return u_clip, applied, u_clip != u, applied != tau
