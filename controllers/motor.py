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
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .jit import kernel
from .robot import Robot
from .state import State

__all__ = ["MotorCommand", "NO_ARRAY", "StepCommand", "command", "torque_to_voltage", "voltage_to_torque", "writeable_c"]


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
    cmd = command(robot, state, torque_nm=writeable_c(torque_nm))
    return MotorCommand(voltage_v=cmd.voltage_v, torque_nm=cmd.torque_nm, saturated=cmd.saturated)


#: The placeholder of an array a :func:`command` does not use (no rows).
NO_ARRAY = np.empty((0, 0))


def writeable_c(a: NDArray) -> NDArray:
    """``a`` if it is a C-ordered, writeable float64 array, else such a copy: what the kernels here are
    compiled for (numba compiles a kernel again for each other layout, dtype or read-only flag)."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=np.float64, order="C")


class StepCommand(NamedTuple):
    """What :func:`command` computed; an array it did not compute has no rows.

    Attributes:
        qdd_rad_s2: qdd* of eq 53 [rad/s^2], ``(B, nv)``.
        torque_cmd_nm: Q_u of eq 53, or the torque given [N m], ``(B, nv)``.
        voltage_v: Terminal voltages, clipped to ``ctrlrange`` [V], ``(B, n_act)``.
        torque_nm: Joint torque the motors apply with these voltages [N m], ``(B, n_act)``.
        saturated: Where the voltage or the torque was clipped, ``(B, n_act)``.
    """

    qdd_rad_s2: NDArray
    torque_cmd_nm: NDArray
    voltage_v: NDArray
    torque_nm: NDArray
    saturated: NDArray


def command(robot: Robot, state: State, *, qdd_r: NDArray = NO_ARRAY, qd_r: NDArray = NO_ARRAY,
            q_r: NDArray = NO_ARRAY, kv: float = 0.0, kq: float = 0.0, torque_nm: NDArray = NO_ARRAY,
            invert: bool = True) -> StepCommand:
    """The end of a control step in one compiled pass: eq 53's torque for the joint reference, unless
    ``torque_nm`` is given, then (if ``invert``) the voltages that apply it.

        qdd* = qdd_r + k_v (qd_r - qd) + k_q (q_r - q),   Q_u = (M + h D) qdd* + qfrc_bias - qfrc_passive
        u = R (tau / (N K) - (1 - E) i) / E + K N qd     (tau = Q_u clipped to the current limit)

    Arrays ``(B, n)`` float64, C-ordered and writeable (one compiled version of the kernel); an
    array not used is :data:`NO_ARRAY`. ``qdd_rad_s2`` has no rows when ``torque_nm`` is given (and
    ``torque_cmd_nm`` is ``torque_nm``), the motor fields none when not ``invert``.
    """
    return StepCommand(*_command(state.buffer, state.layout.offsets(state.batch_size), robot.h_damping, qdd_r,
                                 qd_r, q_r, kv, kq, torque_nm, bool(invert), robot.act_dof, robot.motor_constants))


@kernel
def _command(buffer, at, h_damping, qdd_r, qd_r, q_r, kv, kq, torque_in, invert, act_dof, motors):
    """:func:`command` on a state buffer (fields at the :class:`~arm4dof.controllers.layout.Offsets`
    ``at``); motor a drives dof ``act_dof[a]``, ``motors`` holds the robot's
    :data:`~arm4dof.controllers.robot.MotorConstants` records."""
    nv, n = h_damping.shape[0], act_dof.shape[0]
    given = torque_in.shape[0] > 0
    b = torque_in.shape[0] if given else qdd_r.shape[0]
    qdd = np.empty((0 if given else b, nv))
    torque = torque_in if given else np.empty((b, nv))
    voltage, applied = np.empty((b if invert else 0, n)), np.empty((b if invert else 0, n))
    saturated = np.empty((b if invert else 0, n), dtype=np.bool_)
    for s in range(b):
        if not given:
            for i in range(nv):
                qdd[s, i] = (qdd_r[s, i] + kv * (qd_r[s, i] - buffer[at.qd + s * nv + i])
                             + kq * (q_r[s, i] - buffer[at.q + s * nv + i]))
            for i in range(nv):
                acc = 0.0
                for j in range(nv):
                    acc += buffer[at.mass + (s * nv + i) * nv + j] * qdd[s, j]
                torque[s, i] = (acc + h_damping[i] * qdd[s, i] + buffer[at.bias_nm + s * nv + i]
                                - buffer[at.passive_nm + s * nv + i])
        for a in range(n if invert else 0):
            tau, qd, current = torque[s, act_dof[a]], buffer[at.qd + s * nv + act_dof[a]], buffer[at.current_a + s * n + a]
            limit = motors[a].torque_limit_nm
            tau_lim = min(max(tau, -limit), limit)
            emf = motors[a].emf_v_per_rad_s * qd  # back-EMF K N qd (eq 11)
            u = motors[a].volts_per_nm * tau_lim - motors[a].carry_ohm * current + emf
            voltage[s, a], applied[s, a], u_clipped, _ = _apply(u, qd, current, motors, a)
            saturated[s, a] = u_clipped or tau_lim != tau
    return qdd, torque, voltage, applied, saturated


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
