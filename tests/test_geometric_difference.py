"""The geometric criterion's qdd_r: eq 37 as printed (two backward differences) or the central one.

Truth: the joint references q_r the controller itself reports, differenced here.
"""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.controllers.robot import Robot
from arm4dof.envs.core import DataStepper, ReachTask, Rollout


def _references(arm, difference: str, steps: int = 40):
    robot = Robot(arm)
    ctrl = controllers.make("geometric", robot, difference=difference)
    rollout = Rollout(DataStepper(arm, robot), ReachTask(timestep_s=arm.opt.timestep, duration_s=0.2), ctrl)
    rollout.start()
    out = []
    for _ in range(steps):
        res = rollout.control().result
        out.append((res.q_ref_rad[0].copy(), res.qd_ref_rad_s[0].copy(), res.qdd_ref_rad_s2[0].copy()))
        rollout.advance()
    return [np.array(v) for v in zip(*out)], arm.opt.timestep


@pytest.mark.parametrize("difference", ["backward", "central"])
def test_qdd_r_is_the_stated_difference_of_q_r(arm, difference):
    (q, qd, qdd), h = _references(arm, difference)
    np.testing.assert_allclose(qd[1:], (q[1:] - q[:-1]) / h, rtol=1e-9, atol=1e-9)  # eq 37, first line
    if difference == "backward":  # eq 37 as printed: (q(t) - 2 q(t-h) + q(t-2h)) / h^2
        np.testing.assert_allclose(qdd[2:], (q[2:] - 2 * q[1:-1] + q[:-2]) / h**2, rtol=1e-6, atol=1e-6)
    else:  # central: (q(t+h) - 2 q(t) + q(t-h)) / h^2
        np.testing.assert_allclose(qdd[1:-1], (q[2:] - 2 * q[1:-1] + q[:-2]) / h**2, rtol=1e-6, atol=1e-6)


def test_an_unknown_difference_is_refused(arm):
    with pytest.raises(controllers.ControllerInputError, match="difference"):
        controllers.make("geometric", Robot(arm), difference="forward")
