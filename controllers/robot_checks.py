"""What a model must be for a :class:`~arm4dof.controllers.robot.Robot`, checked once when the robot is built.

Each check raises :class:`~arm4dof.controllers.errors.ModelError` naming the joint, constraint or actuator
at fault and what to change: every joint 1-DOF (hinge or slide); no equality constraint active at the start
and no tendon with a range; every dof driven by exactly one joint-transmission ``<dcmotor>`` commanded by
its terminal voltage, with constants the motor inversion (eqs 9-11) can use and none of the motor features
that inversion leaves out.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .errors import ModelError

__all__ = ["check_actuators", "check_constraints", "check_joints"]


def _name(m: mujoco.MjModel, kind: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, kind, i) or f"#{i}"


def check_joints(m: mujoco.MjModel) -> None:
    """Refuse a model without joints or with a joint that is not 1-DOF, naming the joint and its type."""
    one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    if m.njnt == 0:
        raise ModelError("the model has no joints: the criteria need a chain of hinge joints")
    for j, kind in enumerate(m.jnt_type):
        if int(kind) not in one_dof:
            raise ModelError(f"joint {_name(m, mujoco.mjtObj.mjOBJ_JOINT, j)!r} is a "
                             f"{mujoco.mjtJoint(int(kind)).name.removeprefix('mjJNT_').lower()} joint: every joint "
                             "must be a hinge (or slide), with one dof the criteria resolve")


def check_constraints(m: mujoco.MjModel) -> None:
    """Refuse an equality constraint active at the start or a tendon with a range, naming it: their constraint
    forces are no part of the criteria, which plan free joint motion and compensate only gravity and passive
    forces (eq 53), so the tip would miss (joint ranges are handled, :mod:`~arm4dof.controllers.limits`)."""
    for e in np.flatnonzero(m.eq_active0):
        kind = mujoco.mjtEq(int(m.eq_type[e])).name.removeprefix("mjEQ_").lower()
        raise ModelError(f"the model has the {kind} equality constraint {_name(m, mujoco.mjtObj.mjOBJ_EQUALITY, e)!r}: "
                         "the criteria resolve free joint motion and cannot honour it; remove it from the model")
    for t in np.flatnonzero(m.tendon_limited):
        raise ModelError(f"tendon {_name(m, mujoco.mjtObj.mjOBJ_TENDON, t)!r} has a range "
                         f"{m.tendon_range[t].tolist()}: the criteria cannot honour a tendon's limit; remove its range")


def check_actuators(m: mujoco.MjModel) -> None:
    """Refuse actuators that are not joint-transmission dcmotors, motors whose constants the inversion (eqs 9-11)
    cannot use (:func:`_check_motor_values`) or that model what it leaves out (:func:`_check_motor_physics`),
    and dofs without exactly one, naming them."""
    for a in range(m.nu):
        dc = m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_DCMOTOR
        if not dc or m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            gain = mujoco.mjtGain(int(m.actuator_gaintype[a])).name.removeprefix("mjGAIN_").lower()
            raise ModelError(f"actuator {_name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a)!r} is not a <dcmotor> on a joint "
                             f"(gain type {gain}): the criteria drive DC motors by voltage; replace the actuators "
                             "with dcmotors (arm4dof run --attach-motors DATASHEET.toml)")
    for a in range(m.nu):
        _check_motor_values(m, a)
        _check_motor_physics(m, a)
    dofs = m.jnt_dofadr[m.actuator_trnid[:, 0]].tolist()
    if sorted(dofs) != list(range(m.nv)):
        missing = [_name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.dof_jntid[d])) for d in range(m.nv) if d not in dofs]
        raise ModelError(f"each dof needs exactly one <dcmotor> with a joint transmission; actuated dofs {dofs} of "
                         f"nv={m.nv} (joints without one: {missing}; --attach-motors adds them)")


def _check_motor_values(m: mujoco.MjModel, a: int) -> None:
    """Refuse dcmotor ``a`` whose control is not its terminal voltage (``input``), with a zero or non-finite
    gear N, a resistance R or motor constant K that is not finite and > 0, a ``ctrlrange`` that is unlimited,
    empty or inverted, or a current limit that is not > 0, naming the actuator and the value."""
    name = _name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
    gear, (r, k), (low, high) = float(m.actuator_gear[a, 0]), m.actuator_gainprm[a, :2], m.actuator_ctrlrange[a]
    problem, given = None, mujoco.mj_actuatorInputName(m, a, 0)
    if given != "voltage":  # the motor inversion writes terminal voltages into ctrl
        problem = f"input {given!r}: the controllers command its terminal voltage, input=\"voltage\" (the default)"
    elif not np.isfinite(gear) or gear == 0:
        problem = f"gear {gear:g}: the gear ratio N must be finite and not 0"
    elif not (np.isfinite(r) and r > 0) or not (np.isfinite(k) and k > 0):
        problem = f"resistance {r:g} Ohm and motorconst {k:g} N m/A: both must be finite and > 0"
    elif not m.actuator_ctrllimited[a]:
        problem = f"no ctrlrange (ctrlrange=\"{low:g} {high:g}\" leaves it unlimited): give the drive's voltage range"
    elif not (np.isfinite(low) and np.isfinite(high) and low < high):
        problem = f"ctrlrange [{low:g}, {high:g}] V: the voltage range must be finite with low < high"
    elif m.actuator_forcelimited[a] and not (np.isfinite(limit := m.actuator_forcerange[a, 1]) and limit > 0):
        problem = f"current limit {limit / k:g} A (saturation): it must be finite and > 0"
    if problem is not None:
        raise ModelError(f"actuator {name!r} has {problem}")


def _check_motor_physics(m: mujoco.MjModel, a: int) -> None:
    """Refuse dcmotor ``a`` if it models what the inversion of eqs 9-11 leaves out: a winding resistance that
    follows a thermal model, cogging torque, LuGre friction, a limit on di/dt, a control delay (``delay``), or
    any activation besides the inductance's current; naming the actuator and the feature. (Where MuJoCo keeps
    them: ``dynprm`` [L/R, di/dt max, R_th, C_th, ambient, LuGre stiffness, ...], ``biasprm`` [cogging
    amplitude, poles, phase, ...], ``actuator_delay`` [s].)"""
    dyn, bias = m.actuator_dynprm[a], m.actuator_biasprm[a]
    problem = None
    if dyn[2] != 0 or dyn[3] != 0:
        problem = f"a thermal model (thermal resistance {dyn[2]:g} K/W, capacity {dyn[3]:g} J/K)"
    elif bias[0] != 0:
        problem = f"cogging torque (amplitude {bias[0]:g} N m, {bias[1]:g} poles)"
    elif dyn[5] != 0:
        problem = f"LuGre friction (bristle stiffness {dyn[5]:g} N m/rad)"
    elif dyn[1] != 0:
        problem = f"a current-rate limit ({dyn[1]:g} A/s)"
    elif (delay := float(m.actuator_delay[a])) > 0:
        problem = f"a control delay ({delay:g} s: its voltage acts {delay / m.opt.timestep:.3g} steps late)"
    elif m.actuator_actnum[a] != (1 if dyn[0] > 0 else 0):
        problem = f"{m.actuator_actnum[a]} activation states, where the inversion knows only the inductance's current"
    if problem is not None:
        raise ModelError(f"actuator {_name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a)!r} has {problem}: the motor "
                         "inversion (eqs 9-11) assumes a constant resistance, no cogging, no friction state, no "
                         "di/dt limit and a voltage that acts at once; remove it from the model")
