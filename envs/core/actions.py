"""An agent's action as the rollout's policy: motor voltages, or joint torques through the motor inversion.

The action is held until the next :meth:`ActionPolicy.set` (one control period of
``frame_skip`` physics steps in the environments). Its :class:`ControlResult` carries
what the motors will do with it, from the same DC-motor model as the criteria use
(eqs 9-11): for a voltage action the joint torque the next step applies, for a torque
action the voltages that realise it (:func:`~arm4dof.controllers.motor.torque_to_voltage`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from arm4dof.controllers.base import ControlResult, Reference, consistent_velocity
from arm4dof.controllers.motor import torque_to_voltage, voltage_to_torque
from arm4dof.controllers.pseudoinverse import WeightedPinv
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State
from arm4dof.errors import UsageError

__all__ = ["ACTION_MODES", "ActionPolicy"]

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
        self.action = np.zeros((int(batch_size), robot.gear.size))
        self._pinv = WeightedPinv()

    def set(self, action: NDArray) -> None:
        """Hold ``action`` (validated and clipped by the caller) from now on."""
        self.action = action

    def reset(self) -> None:
        """Hold zero."""
        self.action = np.zeros_like(self.action)

    def start_velocity(self, state: State, ref: Reference) -> NDArray:
        """The minimum-norm joint velocity with J qd = xd_ref(-h/2) (eq 50 with W = I), ``(B, n)``."""
        return consistent_velocity(self._pinv, self.robot, state, ref)

    def __call__(self, state: State, ref: Reference) -> ControlResult:
        """The held action's voltages, the joint torques they apply and the saturation flags."""
        if self.mode == "voltage":
            cmd = voltage_to_torque(self.robot, state, self.action)
            wanted = cmd.torque_nm
        else:
            cmd = torque_to_voltage(self.robot, state, self.action)
            wanted = self.action
        zero, zeros = self._zeros(state.q.shape)
        return ControlResult(voltage_v=cmd.voltage_v, torque_nm=cmd.torque_nm, torque_cmd_nm=wanted,
                             q_ref_rad=state.q, qd_ref_rad_s=state.qd, qdd_ref_rad_s2=zeros,
                             criterion=zero, damping=zero, saturated=cmd.saturated,
                             tip_error_m=ref.x_m - state.tip_m)

    def _zeros(self, shape: tuple[int, int]) -> tuple[NDArray, NDArray]:
        """Read-only zeros ``(B,)`` and ``(B, n)`` for the fields an action has no value for (kept)."""
        if getattr(self, "_zero_shape", None) != shape:
            zero, zeros = np.zeros(shape[0]), np.zeros(shape)
            zero.flags.writeable = zeros.flags.writeable = False
            self._zero_shape, self._zero_arrays = shape, (zero, zeros)
        return self._zero_arrays
