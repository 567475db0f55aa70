"""Any controller from :mod:`arm4dof.controllers` as a policy: observation in, action out.

The observation holds q, qd, the motor currents and the reference (see
:class:`~arm4dof.envs.gym.arm_env.Arm4DOFEnv`), which is all a controller needs: the adapter
rebuilds the dynamics (M, J, Jdot, bias and passive forces) from q and qd on
its own ``MjData`` (one observation) or on its own persistent ``mujoco.batch.Batch``
(a batch of observations, C threads), and calls the controller on the whole
batch at once. The controller sees exactly the :class:`~arm4dof.controllers.state.State`
that the rollout's stepper gives it at the same state. Observations are checked here (shape,
NaN or inf), where they enter; the controller then trusts them.

Example::

    env = gymnasium.make("arm4dof:Arm4DOF-v0")
    policy = ControllerPolicy(controllers.make("velocity", Robot(env.unwrapped.model)))
    obs, _ = env.reset(seed=0); policy.reset()
    obs, *_ = env.step(policy(obs))
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from arm4dof.controllers.base import Controller, Reference
from arm4dof.controllers.state import State, check_state
from arm4dof.envs.core.stepper import BatchStepper, DataStepper, Stepper
from arm4dof.envs.gym.task import observation_slices
from arm4dof.errors import UsageError

__all__ = ["ControllerPolicy"]

ACTIONS = ("voltage", "torque")


class ControllerPolicy:
    """Map observations ``(D,)`` or ``(B, D)`` to voltages (or torques) with a controller.

    Args:
        controller: Any :class:`~arm4dof.controllers.base.Controller`; its robot's model must be the env's.
        action: ``"voltage"`` (the env's default action) or ``"torque"`` (the commanded
            joint torque, for an env made with ``action="torque"``).
        nthread: C threads of the internal batch used for ``(B, D)`` observations; 0 = all CPUs.

    Raises:
        UsageError: On an unknown ``action``.
    """

    def __init__(self, controller: Controller, *, action: str = "voltage", nthread: int = 0) -> None:
        if action not in ACTIONS:
            raise UsageError(f"action must be one of {ACTIONS}, got {action!r}")
        self.controller, self.action, self.nthread = controller, action, int(nthread)
        self.robot = controller.robot
        m = self.robot.model
        self._slices = observation_slices(m.nv, m.nu)
        self._steppers: dict[int, Stepper] = {}
        self._act_src = self.robot.act_index >= 0

    def reset(self) -> None:
        """Reset the controller; call it at every env reset."""
        self.controller.reset()

    def _state(self, q: NDArray, qd: NDArray, current: NDArray) -> State:
        """The controller's state at these q, qd and currents, rebuilt on a stepper of the batch's size."""
        n = q.shape[0]
        if n not in self._steppers:
            m = self.robot.model
            self._steppers = {n: DataStepper(m, self.robot) if n == 1 else
                              BatchStepper(m, n, nthread=self.nthread, robot=self.robot)}
        act = np.zeros((n, self.robot.model.na))
        act[:, self.robot.act_index[self._act_src]] = current[:, self._act_src]
        stepper = self._steppers[n]
        qpos = np.zeros((n, self.robot.model.nq))
        qpos[:, self.robot.qpos_index] = q
        stepper.set_state(np.arange(n), qpos, qd, act)
        return stepper.state()

    def __call__(self, obs: NDArray) -> NDArray:
        """The action for ``obs``; same leading shape as the input."""
        o = np.asarray(obs, dtype=float)
        single = o.ndim == 1
        o = np.atleast_2d(o)
        sl = self._slices
        if o.ndim != 2 or o.shape[1] != sl["xdd_ref_m_s2"].stop:
            raise UsageError(f"observation must have {sl['xdd_ref_m_s2'].stop} entries, got shape {np.shape(obs)}")
        state = check_state(self.robot, self._state(o[:, sl["q_rad"]], o[:, sl["qd_rad_s"]], o[:, sl["current_a"]]))
        ref = Reference.of(o[:, sl["x_ref_m"]], o[:, sl["xd_ref_m_s"]], o[:, sl["xdd_ref_m_s2"]], batch=o.shape[0])
        res = self.controller(state, ref)
        out = res.voltage_v if self.action == "voltage" else res.torque_cmd_nm
        return out[0] if single else out
