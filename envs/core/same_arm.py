"""Whether a :class:`~arm4dof.controllers.robot.Robot` stands for a model: the one check behind the steppers'
``robot`` argument and the rollout's policy.

A robot is read once from the model it was built on (indices, motor constants of eqs 9-11, the h D of eq 53).
It stands for another model when that model is the same object (with the timestep the robot read), or is
equal in everything the robot's controllers use: its sizes, timestep and integrator, its joints and their
ranges, its motors and its damping. Otherwise the state kernel reads at wrong indices, or a controller
mis-controls without a word (another h D, lagged reference, inversion or joint range).
"""

from __future__ import annotations

import mujoco
import numpy as np

from arm4dof.controllers.limits import JointLimits
from arm4dof.errors import UsageError

__all__ = ["arm_difference", "check_same_arm"]

#: The model arrays a robot reads, grouped by what they feed (the group names the difference).
_ARRAYS = (
    ("joints", ("jnt_type", "jnt_qposadr", "dof_jntid", "actuator_trnid")),
    ("motor constants", ("actuator_gear", "actuator_dynprm", "actuator_gainprm", "actuator_biasprm",
                         "actuator_ctrlrange", "actuator_forcelimited", "actuator_forcerange", "actuator_delay")),
    ("damping", ("dof_damping", "dof_armature", "actuator_damping")),
)


def arm_difference(robot, model: mujoco.MjModel) -> str | None:
    """What in ``model`` differs from what ``robot`` read of its own model, as a phrase to follow
    "built for a model ", or None when the robot stands for ``model``."""
    theirs = robot.model
    for names in (("nv", "nu"), ("nq", "na")):
        mine, other = (tuple(int(getattr(m, n)) for n in names) for m in (theirs, model))
        if mine != other:
            return f"with ({', '.join(names)}) = {mine}, the stepper steps one with {other}"
    if robot.timestep_s != model.opt.timestep:  # the robot's own h: its model's may have changed since
        return f"of other timestep than the stepper's ({robot.timestep_s} s, not {model.opt.timestep} s)"
    if theirs is model:
        return None
    if theirs.opt.integrator != model.opt.integrator:
        return "of other integrator than the stepper's (another h D, eq 53)"
    for what, names in _ARRAYS:
        differ = [n for n in names if not np.array_equal(getattr(theirs, n), getattr(model, n))]
        if differ:
            return f"of other {what} than the stepper's ({', '.join(differ)} differ)"
    mine, other = robot.limits, JointLimits.of_model(model)  # the range of an unlimited joint is no one's
    if not all(np.array_equal(getattr(mine, f), getattr(other, f)) for f in ("limited", "low_rad", "high_rad")):
        return "of other joint ranges than the stepper's (jnt_limited or jnt_range differ)"
    return None


def check_same_arm(robot, model: mujoco.MjModel, who: str, fix: str) -> None:
    """Raise :class:`UsageError` naming ``who`` (``"robot"``, ``"policy"``), the difference and the ``fix``
    unless ``robot`` stands for ``model`` (:func:`arm_difference`)."""
    difference = arm_difference(robot, model)
    if difference is not None:
        raise UsageError(f"the {who} was built for a model {difference}: {fix}")
