"""The MCAP recorder as a sink of the rollout: one simulation of a run, one file.

The file's messages are made from the :class:`~arm4dof.envs.core.rollout.StepRecord`
alone: the body frames (``/tf``), the tip orientation and the camera images come from a
private ``MjData`` set to the recorded q (``mj_fwdPosition``), never from the stepper's. So
a run logged by ``arm4dof run --mcap``, by ``arm4dof paper`` or from inside a campaign's
batch gives the same messages for the same run, and logging never simulates anything again.
The logged motor currents are the applied ones, clipped to the current limit
(:meth:`~arm4dof.controllers.robot.Robot.applied_currents`), as in the run's metrics.
"""

from __future__ import annotations

import mujoco
import numpy as np

from arm4dof.envs.logs import foxglove as fx
from arm4dof.envs.logs.recorder import Recorder

__all__ = ["McapSink"]


class McapSink:
    """Write simulation ``member`` of every record to ``recorder``, up to its K (``n_steps``).

    A simulation that diverged is reset by the rollout and its clock restarts; its log ends
    at the last sample before the divergence was found.

    Args:
        recorder: An open :class:`Recorder` of the same model; the caller closes it.
        member: Which simulation of the batch.
        n_steps: Its K; records past it are not written (None: every record).
        diagnostics: Write ``/controller`` (the criterion, damping, saturation); False for a policy
            without a criterion, such as an agent's action.
    """

    def __init__(self, recorder: Recorder, *, member: int = 0, n_steps: int | None = None,
                 diagnostics: bool = True) -> None:
        self.recorder, self.member, self.n_steps, self.diagnostics = recorder, int(member), n_steps, diagnostics
        self.robot = recorder.robot
        self._data = mujoco.MjData(recorder.model)
        self._quat = np.zeros(4)

    def __call__(self, record) -> None:
        i = self.member
        if record.diverged[i] or (self.n_steps is not None and record.step[i] > self.n_steps):
            return
        s, r, robot, d = record.state, record.result, self.robot, self._data
        d.qpos[robot.qpos_index], d.qvel[:] = s.q[i], s.qd[i]
        mujoco.mj_fwdPosition(robot.model, d)
        mujoco.mju_mat2Quat(self._quat, d.site_xmat[robot.site_id])
        diagnostics = {"criterion": float(r.criterion[i]), "damping": float(r.damping[i]),
                       "saturated": r.saturated[i]} if self.diagnostics else {}
        sample = fx.StepSample(time_s=float(s.time_s[i]), q_rad=s.q[i], qd_rad_s=s.qd[i],
                               torque_nm=r.torque_nm[i], voltage_v=r.voltage_v[i],
                               current_a=robot.applied_currents(s.current_a[i]),
                               tip_m=s.tip_m[i], ref_m=record.ref.x_m[i], tip_quat=self._quat.copy(), **diagnostics)
        self.recorder.write_sample(d, sample)
