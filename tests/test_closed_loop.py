"""Closed loop on the paper's reach (eqs 90-91, T = 1 s, 1 kHz) in MuJoCo with the DC motors.

Independent truths: the reference of eq 90 (the tip must stay within 1 mm of it),
the actuators' ``ctrlrange``, the torque MuJoCo itself applies (``qfrc_actuator``),
and for the velocity criterion an RK4 integration of qd = J_W^PI(q) xd(t) with a
Jacobian from hand-written forward kinematics (eq 89), not from MuJoCo.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.assets import model_path
from arm4dof.controllers.pseudoinverse import WeightedPinv
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.weights import synergy_matrix
from arm4dof.envs.core import DataStepper, ReachTask, Rollout, Trace, simulate
from arm4dof.envs.core.trajectory import HumanLikeReach

TIP_TOL_M = 1e-3
REACH = HumanLikeReach()


def run(model: mujoco.MjModel, name: str, **options) -> Trace:
    """Simulate the paper's reach for 1 s with controller ``name``, from q = 0 at the consistent velocity."""
    ctl = controllers.make(name, Robot(model), **options)
    return simulate(ctl, ReachTask(timestep_s=model.opt.timestep))


def assert_tracks(model: mujoco.MjModel, ro: Trace) -> None:
    """Tip within 1 mm at all times, voltages in ctrlrange, no saturation, all finite."""
    assert len(ro.time_s) == 1001 and ro.time_s[-1] == pytest.approx(1.0)
    assert np.all(np.isfinite(ro.q_rad)) and np.all(np.isfinite(ro.voltage_v))
    assert ro.tip_error_m.max() < TIP_TOL_M, f"max tip error {ro.tip_error_m.max():.3e} m"
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    assert np.all(ro.voltage_v >= lo) and np.all(ro.voltage_v <= hi)
    assert not ro.saturated.any()
    # The reach really happened: the tip ends at x_k of eq 90.
    np.testing.assert_allclose(ro.tip_m[-1], REACH.end_m, atol=TIP_TOL_M)


#: Eq 64 as printed (kappa = 0) leaves the null space to gravity: see the test of its own below.
SMOOTH = sorted(set(controllers.CONTROLLERS) - {"energy"})


@pytest.mark.parametrize("name", SMOOTH)
def test_every_controller_tracks_the_paper_reach_within_1_mm(arm, name):
    assert_tracks(arm, run(arm, name))


def test_eq64_as_printed_tracks_but_its_self_motion_saturates_the_motors_at_the_end(arm):
    """kappa = 0: the tip stays within 1 mm, but nothing damps the null space; the arm swings
    (|qd4| past 4 rad/s, q4 past -3 rad) and the last steps need more than the motors give."""
    ro = run(arm, "energy")
    assert ro.tip_error_m.max() < TIP_TOL_M
    steps = np.flatnonzero(ro.saturated.any(axis=1))
    assert 0 < len(steps) < 50 and steps.min() > 900, steps
    assert np.abs(ro.qd_rad_s[:, 3]).max() > 4.0 and ro.q_rad[-1, 3] < -3.0
    reg = run(arm, "energy_regularised")
    assert np.abs(reg.qd_rad_s).max() < 2.0 and not reg.saturated.any()


@pytest.mark.parametrize("name", ["velocity", "acceleration"])
def test_paper_weights_track_within_1_mm(arm, name):
    assert_tracks(arm, run(arm, name, weights="paper"))


# ---------------------------------------------------------------- torque to voltage in closed loop

def arm_with_inductance(inductance_h: float) -> mujoco.MjModel:
    """The shipped arm with every dcmotor's winding inductance replaced, via ``MjSpec``."""
    spec = mujoco.MjSpec.from_file(str(model_path()))
    compiled = spec.compile()
    for a, act in enumerate(spec.actuators):
        r, k = compiled.actuator_gainprm[a, :2]
        act.set_to_dcmotor(motorconst=[k, k], resistance=r, inductance=[inductance_h, 0.0],
                           saturation=[0.0, compiled.actuator_forcerange[a, 1] / k, 0.0])
    return spec.compile()


@pytest.mark.parametrize("inductance", ["off", "on"])
@pytest.mark.parametrize("name", ["geometric", "energy", "energy_regularised"])
def test_applied_joint_torque_equals_the_commanded_torque(arm, name, inductance):
    """qfrc_actuator after mj_step2 equals the criterion's torque: 1e-6 N m with L = 0, 1e-9 with L on.

    With inductance MuJoCo integrates the current ODE exactly over the step, and
    the motor inversion inverts that exact update, so the match is to rounding too;
    we state 1e-9 N m for that case.
    """
    if inductance == "off":
        model, tol = arm_with_inductance(0.0), 1e-6
        assert model.na == 0 and np.all(model.actuator_dynprm[:, 0] == 0)
    else:
        model, tol = arm, 1e-9
        assert model.na == 4 and np.all(model.actuator_dynprm[:, 0] > 0)
    errors: list[float] = []
    stepper = DataStepper(model)
    rollout = Rollout(stepper, ReachTask(timestep_s=model.opt.timestep), controllers.make(name, stepper.robot))
    rollout.start()
    for _ in range(900):  # eq 64 as printed saturates past step 980 (above)
        res = rollout.control().result
        rollout.advance()  # qfrc_actuator now holds the torque of the step just taken
        assert not res.saturated.any()
        errors.append(float(np.abs(stepper.data.qfrc_actuator - res.torque_cmd_nm[0]).max()))
    assert len(errors) == 900
    assert max(errors) < tol, f"max |qfrc_actuator - commanded| = {max(errors):.3e} N m"


# ---------------------------------------------------------------- velocity path against RK4

def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def paper_kinematics(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tip position (eq 89) and its Jacobian, by hand for the paper's arm.

    Frames: A02 = Rz(q1) Ry(q2) (eq 87), segment 2 along y, q3 about x, segment 3
    along z, q4 about z, segment 4 along x; 1 m segments. J's column i is
    axis_i x (tip - joint_i).
    """
    r1 = _rot(2, q[0])
    r2 = r1 @ _rot(1, q[1])
    r3 = r2 @ _rot(0, q[2])
    r4 = r3 @ _rot(2, q[3])
    p3 = r2 @ np.array([0.0, 1.0, 0.0])
    p4 = p3 + r3 @ np.array([0.0, 0.0, 1.0])
    tip = p4 + r4 @ np.array([1.0, 0.0, 0.0])
    axes = [r1[:, 2], r2[:, 1], r3[:, 0], r4[:, 2]]
    origins = [np.zeros(3), np.zeros(3), p3, p4]
    jac = np.stack([np.cross(a, tip - o) for a, o in zip(axes, origins)], axis=1)
    return tip, jac


def test_hand_kinematics_matches_mujoco(arm):
    """Guard for the reference itself: eq 89 by hand equals MuJoCo's site and mj_jacSite."""
    robot = Robot(arm)
    data = mujoco.MjData(arm)
    rng = np.random.default_rng(0)
    for _ in range(10):
        data.qpos[:] = rng.uniform(-np.pi, np.pi, 4)
        mujoco.mj_forward(arm, data)
        tip, jac = paper_kinematics(data.qpos.copy())
        jac_mj = np.zeros((3, 4))
        mujoco.mj_jacSite(arm, data, jac_mj, None, robot.site_id)
        np.testing.assert_allclose(tip, data.site_xpos[robot.site_id], atol=1e-12)
        np.testing.assert_allclose(jac, jac_mj, atol=1e-12)


def rk4_velocity_path(weight: np.ndarray, times: np.ndarray, substeps: int) -> np.ndarray:
    """Integrate qd = J_W^PI(q) xd(t) from q = 0 with RK4, ``substeps`` per sample interval."""
    pinv = WeightedPinv(threshold=1e-9, max_damping=1e-9)

    def f(t: float, q: np.ndarray) -> np.ndarray:
        _, jac = paper_kinematics(q)
        xd = REACH(t)[1]
        return pinv.solve(jac[None], weight, xd[None]).x[0]

    q = np.zeros(4)
    out = [q.copy()]
    for t0, t1 in zip(times[:-1], times[1:]):
        dt = (t1 - t0) / substeps
        t = t0
        for _ in range(substeps):
            k1 = f(t, q)
            k2 = f(t + dt / 2, q + dt / 2 * k1)
            k3 = f(t + dt / 2, q + dt / 2 * k2)
            k4 = f(t + dt, q + dt * k3)
            q = q + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += dt
        out.append(q.copy())
    return np.array(out)


def test_velocity_controller_path_matches_rk4(arm):
    ro = run(arm, "velocity")
    weight = synergy_matrix(Robot(arm))
    samples = np.arange(0, 1000, 10)  # compare every 10 ms
    ref = rk4_velocity_path(weight, ro.time_s[samples], substeps=8)  # 1.25 ms RK4 steps
    # The RK4 path itself stays on the task: its tip follows eq 90.
    tips = np.array([paper_kinematics(q)[0] for q in ref])
    np.testing.assert_allclose(tips, REACH(ro.time_s[samples])[0], atol=1e-6)
    err = np.abs(ro.q_rad[samples] - ref).max()
    assert err < 5e-3, f"joint path differs from RK4 by {err:.3e} rad"
