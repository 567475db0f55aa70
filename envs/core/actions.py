"""An agent's action as the rollout's policy: motor voltages, or joint torques through the motor inversion.

The action is held until the next :meth:`ActionPolicy.set` (one control period of
``frame_skip`` physics steps in the environments). Its result carries what the motors
will do with it, from the same DC-motor model as the criteria use (eqs 9-11): for a
voltage action the joint torque the next step applies, for a torque action the voltages
that realise it (:func:`~arm4dof.controllers.motor.torque_to_voltage`).

A voltage action's result is an :class:`ActionResult`: its voltages are the held action
clipped to ``ctrlrange`` (set once per period), and its motor fields come from
:func:`~arm4dof.controllers.motor.voltage_to_torque` when a sink first reads them, from the
state it was made for (a state does not change), so a step nobody inspects costs no motor model.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from arm4dof.controllers.base import ControlResult, Reference, consistent_velocity
from arm4dof.controllers.motor import MotorCommand, torque_to_voltage, voltage_to_torque
from arm4dof.controllers.pseudoinverse import WeightedPinv
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State
from arm4dof.errors import UsageError

__all__ = ["ACTION_MODES", "ActionPolicy", "ActionResult"]

#: What an action is: terminal voltages [V] or joint torques [N m].
ACTION_MODES = ("voltage", "torque")


class ActionPolicy:
    """Apply a held action ``(B, n_act)`` in SI units.

    Args:
        robot: The arm.
        batch_size: B.
        mode: ``"voltage"`` or ``"torque"``.
    """

    name = "action"

    def __init__(self, robot: Robot, batch_size: int, mode: str = "voltage") -> None:
        if mode not in ACTION_MODES:
            raise UsageError(f"action must be one of {ACTION_MODES}, got {mode!r}")
        self.robot, self.mode = robot, mode
        b = int(batch_size)  # the limits per simulation: a ufunc on equal shapes skips broadcasting's overhead
        self._u_low, self._u_high = (np.tile(robot.ctrlrange_v[:, i], (b, 1)) for i in (0, 1))
        self._pinv = WeightedPinv()
        self._zero_arrays, self._nv = (np.zeros(0), np.zeros((0, 0))), robot.nv
        self.set(np.zeros((int(batch_size), robot.gear.size)))

    def set(self, action: NDArray) -> None:
        """Hold ``action`` (validated and clipped by the caller) from now on."""
        self.action = action
        if self.mode == "voltage":  # the motor model's clip (eq 9's u inside ctrlrange), once per period
            self._voltage = np.minimum(np.maximum(action, self._u_low), self._u_high)

    def reset(self, ids: NDArray | None = None) -> None:
        """Hold zero; for members ``ids`` only, nothing (an action has no state: the caller sets the held
        action of every member before the next control)."""
        if ids is None:
            self.set(np.zeros_like(self.action))

    def start_velocity(self, state: State, ref: Reference) -> NDArray:
        """The minimum-norm joint velocity with J qd = xd_ref(-h/2) (eq 50 with W = I), ``(B, n)``."""
        return consistent_velocity(self._pinv, self.robot, state, ref)

    def __call__(self, state: State, ref: Reference) -> ControlResult | ActionResult:
        """The held action's voltages, the joint torques they apply and the saturation flags."""
        zero, zeros = self._zeros(state.batch_size, self._nv)
        if self.mode == "voltage":
            return ActionResult(self, state, ref, zero, zeros)
        cmd = torque_to_voltage(self.robot, state, self.action)
        return ControlResult(voltage_v=cmd.voltage_v, torque_nm=cmd.torque_nm, torque_cmd_nm=self.action,
                             q_ref_rad=state.q, qd_ref_rad_s=state.qd, qdd_ref_rad_s2=zeros,
                             criterion=zero, damping=zero, saturated=cmd.saturated,
                             tip_error_m=ref.x_m - state.tip_m)

    def _zeros(self, b: int, n: int) -> tuple[NDArray, NDArray]:
        """Read-only zeros ``(B,)`` and ``(B, n)`` for the fields an action has no value for (kept)."""
        if self._zero_arrays[1].shape != (b, n):
            zero, zeros = np.zeros(b), np.zeros((b, n))
            zero.flags.writeable = zeros.flags.writeable = False
            self._zero_arrays = (zero, zeros)
        return self._zero_arrays

class ActionResult:
    """The :class:`ControlResult` of a held voltage action, with the same fields (see there).

    ``voltage_v`` is the held voltage; ``torque_nm`` (= ``torque_cmd_nm``) and ``saturated``
    come from the motor model on first read; ``q_ref_rad``, ``qd_ref_rad_s`` are the state's
    q and qd (an action has no joint reference) and ``tip_error_m`` is x_ref - x.
    """

    __slots__ = ("voltage_v", "qdd_ref_rad_s2", "criterion", "damping", "_robot", "_action", "_state", "_ref", "_cmd")

    def __init__(self, policy: ActionPolicy, state: State, ref: Reference, zero: NDArray, zeros: NDArray) -> None:
        self.voltage_v, self._robot, self._action = policy._voltage, policy.robot, policy.action
        self._state, self._ref, self._cmd = state, ref, None
        self.qdd_ref_rad_s2, self.criterion, self.damping = zeros, zero, zero

    def _motors(self) -> MotorCommand:
        if self._cmd is None:
            self._cmd = voltage_to_torque(self._robot, self._state, self._action)
        return self._cmd

    @property
    def torque_nm(self) -> NDArray:
        """Joint torques the motors apply with the held voltages [N m], ``(B, n_act)``."""
        return self._motors().torque_nm

    torque_cmd_nm = torque_nm

    @property
    def saturated(self) -> NDArray:
        """Where the voltage or the current limit clipped, ``(B, n_act)``."""
        return self._motors().saturated

    @property
    def q_ref_rad(self) -> NDArray:
        """The state's q [rad]."""
        return self._state.q

    @property
    def qd_ref_rad_s(self) -> NDArray:
        """The state's qd [rad/s]."""
        return self._state.qd

    @property
    def tip_error_m(self) -> NDArray:
        """x_ref - x [m], ``(B, 3)``."""
        return self._ref.x_m - self._state.tip_m

    singular = ControlResult.singular
    any_saturated = ControlResult.any_saturated
