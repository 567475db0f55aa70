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

from .compiled import NO_ARRAY, kernels  # NO_ARRAY: an array a command does not use
from .errors import ControllerInputError
from .robot import Robot
from .state import State

_motor = kernels("controllers._motor")  # controllers/_motor.pyx, compiled at install

__all__ = ["MotorCommand", "NO_ARRAY", "StepCommand", "command", "torque_to_voltage", "voltage_to_torque"]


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
    cmd = command(robot, state, torque_nm=_rows_of(state, "torque_nm", torque_nm, robot.nv))
    return MotorCommand(voltage_v=cmd.voltage_v, torque_nm=cmd.torque_nm, saturated=cmd.saturated)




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

    Arrays ``(B, n)`` float64 and C-ordered (the compiled kernel, ``controllers/_motor.pyx``, reads
    them so and raises TypeError naming one that is not); an array not used is :data:`NO_ARRAY`.
    ``qdd_rad_s2`` has no rows when ``torque_nm`` is given (and ``torque_cmd_nm`` is ``torque_nm``),
    the motor fields none when not ``invert``.
    """
    return StepCommand(*_motor.command(state.buffer, state.layout.offsets(state.batch_size), robot.h_damping, qdd_r,
                                       qd_r, q_r, kv, kq, torque_nm, invert, robot.act_dof, robot.motor_constants))


def _rows_of(state: State, name: str, value: NDArray, width: int) -> NDArray:
    """``value`` as a C-ordered float64 ``(B, width)`` array for ``state``'s B simulations.

    Raises:
        ControllerInputError: Naming ``name`` and the shape it must have.
    """
    arr = np.ascontiguousarray(value, dtype=np.float64)
    if arr.shape != (state.batch_size, width):
        raise ControllerInputError(f"{name} must have shape ({state.batch_size}, {width}) for this state, "
                                   f"got {arr.shape}")
    return arr


def voltage_to_torque(robot: Robot, state: State, voltage_v: NDArray) -> MotorCommand:
    """The joint torque the next step applies for terminal voltages ``voltage_v`` ``(B, n_act)`` (eqs 9-11).

        u' = clip(u, ctrlrange),   i+ = E/R (u' - K N qd) + (1 - E) i,   tau = clip(N K i+, +-N K i_max)

    the same forward model that :func:`torque_to_voltage` inverts; ``saturated`` marks a clipped
    voltage or torque.
    """
    at = state.layout.offsets(state.batch_size)
    voltage, applied, saturated = _motor.forward_motors(_rows_of(state, "voltage_v", voltage_v, robot.act_dof.size),
                                                        state.buffer, at.qd, at.current_a, robot.nv,
                                                        robot.act_dof, robot.motor_constants)
    return MotorCommand(voltage_v=voltage, torque_nm=applied, saturated=saturated)
