"""Any controller from :mod:`controllers` as a policy: observation in, action out.

The observation holds q, qd, the motor currents and the reference (see
:class:`~arm4dof.envs.gym.arm_env.Arm4DOFEnv`), which is all a controller needs: the adapter
rebuilds the dynamics (M, J, Jdot, bias and passive forces) from q and qd on
its own ``MjData`` (one observation) or on its own persistent ``mujoco.batch.Batch``
(a batch of observations, C threads), and calls the controller on the whole
batch at once. The controller sees exactly the :class:`~arm4dof.controllers.state.State`
that ``arm4dof.envs.core.simulate`` would give it at the same state.

Example::

    env = gymnasium.make("Arm4DOF-v0")
    policy = ControllerPolicy(controllers.make("velocity", Robot(env.unwrapped.model)))
    obs, _ = env.reset(seed=0); policy.reset()
    obs, *_ = env.step(policy(obs))
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import batch as mjbatch
from numpy.typing import NDArray

from arm4dof.controllers.base import Controller, Reference
from arm4dof.controllers.state import BATCH_FIELDS, State

from arm4dof.envs.gym.task import observation_slices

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
        ValueError: On an unknown ``action``.
    """

    def __init__(self, controller: Controller, *, action: str = "voltage", nthread: int = 0) -> None:
        if action not in ACTIONS:
            raise ValueError(f"action must be one of {ACTIONS}, got {action!r}")
        self.controller, self.action, self.nthread = controller, action, int(nthread)
        self.robot = controller.robot
        m = self.robot.model
        self._data = mujoco.MjData(m)
        self._slices = observation_slices(m.nv, m.nu)
        self._batch: mjbatch.Batch | None = None
        self._fields: dict[str, NDArray] = {}
        self._act_src = self.robot.act_index >= 0

    def reset(self) -> None:
        """Reset the controller; call it at every env reset."""
        self.controller.reset()

    def _act(self, current: NDArray) -> NDArray:
        """Currents ``(B, n_act)`` -> activation rows ``(B, na)``."""
        act = np.zeros((current.shape[0], self.robot.model.na))
        act[:, self.robot.act_index[self._act_src]] = current[:, self._act_src]
        return act

    def _state_single(self, q: NDArray, qd: NDArray, current: NDArray) -> State:
        m, d = self.robot.model, self._data
        d.qpos[self.robot.qpos_index], d.qvel[:] = q[0], qd[0]
        d.act[:] = self._act(current)[0]
        mujoco.mj_fwdPosition(m, d)
        mujoco.mj_fwdVelocity(m, d)
        return State.from_data(self.robot, d)

    def _state_batch(self, q: NDArray, qd: NDArray, current: NDArray) -> State:
        n = q.shape[0]
        if self._batch is None or self._batch.nsim != n:
            self._batch = mjbatch.Batch(self.robot.model, n, self.nthread, persistent=True)
            self._fields = {name: self._batch.bind(name) for name in BATCH_FIELDS}
        f = self._fields
        f["qpos"][:, self.robot.qpos_index], f["qvel"][:] = q, qd
        if self.robot.model.na:
            f["act"][:] = self._act(current)
        self._batch.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)
        return State.from_batch(self.robot, f)

    def __call__(self, obs: NDArray) -> NDArray:
        """The action for ``obs``; same leading shape as the input."""
        o = np.asarray(obs, dtype=float)
        single = o.ndim == 1
        o = np.atleast_2d(o)
        sl = self._slices
        if o.shape[1] != sl["xdd_ref_m_s2"].stop:
            raise ValueError(f"observation must have {sl['xdd_ref_m_s2'].stop} entries, got {o.shape[1]}")
        q, qd, cur = o[:, sl["q_rad"]], o[:, sl["qd_rad_s"]], o[:, sl["current_a"]]
        state = self._state_single(q, qd, cur) if o.shape[0] == 1 else self._state_batch(q, qd, cur)
        ref = Reference(o[:, sl["x_ref_m"]], o[:, sl["xd_ref_m_s"]], o[:, sl["xdd_ref_m_s2"]])
        res = self.controller(state, ref)
        out = res.voltage_v if self.action == "voltage" else res.torque_cmd_nm
        return out[0] if single else out
