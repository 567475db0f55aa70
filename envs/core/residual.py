"""A criterion with an agent's bounded correction on top: the residual policy of ``Arm4DOF-v1``.

Every physics step the criterion (any controller of :mod:`arm4dof.controllers`) runs exactly
as in ``arm4dof run``: tip feedback, resolution, eq 53, the motor inversion (eqs 9-11). The
agent's held action a in [-1, 1]^n adds a joint-torque correction to the criterion's command,

    tau = tau_criterion + scale * a      [N m]

which the same motor inversion turns into voltages (:func:`~arm4dof.controllers.motor.torque_to_voltage`,
clipped to the current limit and ``ctrlrange``). With a = 0 the criterion's own result is
returned unchanged, so an episode with zero actions is the criterion's run, bit for bit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from arm4dof.controllers.base import ControlResult, Controller, Reference
from arm4dof.controllers.motor import torque_to_voltage
from arm4dof.controllers.state import State
from arm4dof.errors import UsageError

__all__ = ["ResidualPolicy"]


class ResidualPolicy:
    """A controller plus a held torque correction ``scale * action`` per joint, for B simulations.

    Args:
        controller: The criterion (its robot is the arm's).
        batch_size: B.
        scale_nm: Torque of a full action (|a| = 1) per joint [N m], > 0 and at most the largest joint
            torque a motor can give (``robot.joint_torque_limit_nm``, h = 47.07 N m on the shipped arm):
            beyond it a full correction saturates every motor.

    Raises:
        UsageError: On a scale that is not a number in (0, h], naming ``residual_scale_nm``.
    """

    name = "residual"

    def __init__(self, controller: Controller, batch_size: int, scale_nm: float) -> None:
        limits = np.asarray(controller.robot.joint_torque_limit_nm, dtype=float)
        limit = float(limits[np.isfinite(limits)].max()) if np.isfinite(limits).any() else np.inf
        number = isinstance(scale_nm, (int, float, np.integer, np.floating)) and not isinstance(scale_nm, bool)
        scale = float(scale_nm) if number else np.nan
        if not (np.isfinite(scale) and 0 < scale <= limit):
            raise UsageError(f"residual_scale_nm must be a number of N m in (0, {limit:.4g}] (the largest joint "
                             f"torque of the motors), got {scale_nm!r}")
        self.controller, self.robot, self.scale_nm = controller, controller.robot, scale
        self.set(np.zeros((int(batch_size), self.robot.nv)))

    def set(self, action: NDArray) -> None:
        """Hold the normalised correction ``action`` ``(B, nv)`` in [-1, 1] (clipped by the caller)."""
        self.action = action
        self._zero = not action.any()
        self._torque = self.scale_nm * action

    def reset(self, ids: NDArray | None = None) -> None:
        """Hold zero and reset the criterion; for members ``ids`` only, reset their criterion state (the
        caller sets the held correction of every member before the next control)."""
        if ids is not None:
            self.controller.reset(ids)
            return
        self.set(np.zeros_like(self.action))
        self.controller.reset()

    def start_velocity(self, state: State, ref: Reference) -> NDArray:
        """The criterion's own start velocity (the core's start rule)."""
        return self.controller.start_velocity(state, ref)

    def __call__(self, state: State, ref: Reference) -> ControlResult:
        """The criterion's step, its torque command corrected by the held action."""
        res = self.controller(state, ref)
        if self._zero:
            return res
        torque = res.torque_cmd_nm + self._torque
        cmd = torque_to_voltage(self.robot, state, torque)
        return ControlResult(voltage_v=cmd.voltage_v, torque_nm=cmd.torque_nm, torque_cmd_nm=torque,
                             q_ref_rad=res.q_ref_rad, qd_ref_rad_s=res.qd_ref_rad_s,
                             qdd_ref_rad_s2=res.qdd_ref_rad_s2, criterion=res.criterion, damping=res.damping,
                             saturated=cmd.saturated, tip_error_m=res.tip_error_m)
