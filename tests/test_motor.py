"""The shipped DC motors against eqs 9-11 solved by hand, and the torque-to-voltage inverse.

With MuJoCo's one constant K = sqrt(Kt Ke) for torque and back-EMF, gear N,
rotor friction B and a joint load Q = 0 (gravity off, the other joints removed):

    u = R i + L di/dt + K N qd          (eqs 9, 11)
    N K i = N^2 I qdd + N^2 B qd + Q    (eqs 10, 11)

Steady state (di/dt = 0, qdd = 0, Q = 0):  qd = K u / (N (K^2 + R B)),  i = N B qd / K.
Locked rotor (qd = 0):  i(t) = (u / R)(1 - exp(-t R / L)),  joint torque N K i -> N K u / R,
clipped at the current limit: |N K i| <= N K i_max.
The expected values use the datasheet numbers typed in below, not the model's.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from arm4dof.assets import load_model, model_path
from arm4dof.controllers.motor import torque_to_voltage
from arm4dof.controllers.robot import MotorConstants, Robot
from arm4dof.controllers.state import State

# maxon RE 40 148877, GP 42 C 156:1, ESCON 50/5 (5 A continuous): see assets/arm4dof.xml.
R_OHM, KT, KE, L_H, B_NMS, GEAR, I_MAX_A, U_MAX_V = 1.16, 0.0603, 0.0604, 0.33e-3, 5.24e-6, 156.0, 5.0, 48.0
K = np.sqrt(KT * KE)


def single_joint(joint: str, *, tau_e_s: float | None = None, no_inductance: bool = False) -> mujoco.MjModel:
    """The shipped arm with only ``joint`` and its motor left, gravity off.

    Args:
        joint: The joint to keep; the others are deleted (frozen at q = 0).
        tau_e_s: If given, rebuild the motor with L = tau_e_s * R_datasheet.
        no_inductance: Rebuild the motor with L = 0 (algebraic current).
    """
    spec = mujoco.MjSpec.from_file(str(model_path()))
    spec.option.gravity = [0.0, 0.0, 0.0]
    for act in list(spec.actuators):
        if act.target != joint:
            spec.delete(act)
    for jnt in list(spec.joints):
        if jnt.name != joint:
            spec.delete(jnt)
    if tau_e_s is not None or no_inductance:
        _rebuild_motors(spec, 0.0 if no_inductance else tau_e_s * R_OHM)
    return spec.compile()


def _rebuild_motors(spec: mujoco.MjSpec, inductance_h: float) -> None:
    """Re-declare every dcmotor with its own R, K and current limit but a new inductance."""
    model = spec.compile()
    for a, act in enumerate(spec.actuators):
        r, k = model.actuator_gainprm[a, :2]
        act.set_to_dcmotor(motorconst=[k, k], resistance=r, inductance=[inductance_h, 0.0],
                           saturation=[0.0, model.actuator_forcerange[a, 1] / k, 0.0])


def test_shipped_motor_constants_are_the_datasheet(arm):
    np.testing.assert_allclose(arm.actuator_gainprm[:, 0], R_OHM, rtol=1e-12)
    np.testing.assert_allclose(arm.actuator_gainprm[:, 1], K, rtol=1e-12)
    np.testing.assert_allclose(arm.actuator_dynprm[:, 0], L_H / R_OHM, rtol=1e-12)
    np.testing.assert_allclose(arm.actuator_gear[:, 0], GEAR, rtol=0)
    np.testing.assert_allclose(arm.actuator_forcerange[:, 1], K * I_MAX_A, rtol=1e-12)
    np.testing.assert_allclose(arm.actuator_ctrlrange[:, 1], U_MAX_V, rtol=0)


@pytest.mark.parametrize("joint", ["q1", "q2", "q3", "q4"])
def test_voltage_step_reaches_the_steady_speed_of_eqs_9_11(joint):
    model = single_joint(joint)
    data = mujoco.MjData(model)
    data.ctrl[0] = U_MAX_V
    for _ in range(int(2.0 / model.opt.timestep)):  # >= 50 mechanical time constants
        mujoco.mj_step(model, data)
    speed = K * U_MAX_V / (GEAR * (K**2 + R_OHM * B_NMS))
    assert data.qvel[0] == pytest.approx(speed, rel=1e-9)
    assert data.act[0] == pytest.approx(GEAR * B_NMS * speed / K, rel=1e-6)


@pytest.mark.parametrize("voltage_v", [0.5, -2.0, U_MAX_V])
def test_stall_torque_is_n_k_u_over_r_clipped_by_the_current_limit(voltage_v):
    model = single_joint("q2", no_inductance=True)
    data = mujoco.MjData(model)
    data.ctrl[0] = voltage_v
    mujoco.mj_forward(model, data)  # qd = 0: the rotor is at stall
    limit = GEAR * K * I_MAX_A
    expected = np.clip(GEAR * K * voltage_v / R_OHM, -limit, limit)
    assert data.qfrc_actuator[0] == pytest.approx(expected, rel=1e-12)
    if voltage_v == U_MAX_V:
        assert abs(data.qfrc_actuator[0]) == pytest.approx(47.07, abs=0.01)  # h of eq 12


def test_locked_rotor_current_rises_with_time_constant_l_over_r():
    tau_e = 0.020  # L / R = 20 ms, resolved over 20 steps of 1 ms
    model = single_joint("q3", tau_e_s=tau_e)
    data = mujoco.MjData(model)
    voltage = 0.5  # i_ss = 0.43 A, far below the 5 A limit
    data.ctrl[0] = voltage
    times, currents, torques = [], [], []
    for _ in range(100):
        mujoco.mj_step(model, data)
        data.qpos[:], data.qvel[:] = 0.0, 0.0  # lock the rotor exactly: qd = 0 at every step
        times.append(data.time)
        currents.append(data.act[0])
        torques.append(data.qfrc_actuator[0])
    t, i = np.array(times), np.array(currents)
    i_ss = voltage / R_OHM
    # MuJoCo integrates the linear current ODE exactly over each step.
    np.testing.assert_allclose(i, i_ss * -np.expm1(-t / tau_e), rtol=1e-10)
    # The applied torque is the new current's: N K i.
    np.testing.assert_allclose(torques, GEAR * K * i, rtol=1e-10)
    # A log-linear fit of 1 - i / i_ss recovers the time constant.
    slope = np.polyfit(t[:60], np.log1p(-i[:60] / i_ss), 1)[0]
    assert -1.0 / slope == pytest.approx(tau_e, rel=1e-6)


def _arm_without_inductance() -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(model_path()))
    _rebuild_motors(spec, 0.0)
    return spec.compile()


@pytest.mark.parametrize("inductance", ["on", "off"])
def test_torque_to_voltage_realises_the_commanded_torque(inductance):
    model = load_model() if inductance == "on" else _arm_without_inductance()
    robot = Robot(model)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    for _ in range(50):
        data.qpos[:] = rng.uniform(-np.pi, np.pi, 4)
        data.qvel[:] = rng.uniform(-2, 2, 4)
        data.act[:] = rng.uniform(-2, 2, model.na)
        mujoco.mj_forward(model, data)
        torque = rng.uniform(-20, 20, 4)
        cmd = torque_to_voltage(robot, State.from_data(robot, data), torque[None])
        assert not cmd.saturated.any()
        data.ctrl[:] = cmd.voltage_v[0]
        mujoco.mj_step(model, data)
        np.testing.assert_allclose(data.qfrc_actuator, torque, rtol=0, atol=1e-9)
        np.testing.assert_allclose(cmd.torque_nm[0], torque, rtol=0, atol=1e-9)


def test_motor_constants_are_the_datasheet_by_name(arm):
    """Each named constant of the inversion against its formula in the datasheet numbers."""
    consts = Robot(arm).motor_constants
    assert consts.dtype == MotorConstants and not consts.flags.writeable
    e = -np.expm1(-arm.opt.timestep * R_OHM / L_H)  # E = 1 - exp(-h R / L)
    expected = {"torque_limit_nm": GEAR * K * I_MAX_A, "volts_per_nm": R_OHM / (GEAR * K * e),
                "carry_ohm": R_OHM * (1 - e) / e, "emf_v_per_rad_s": K * GEAR, "amps_per_volt": e / R_OHM,
                "current_kept": 1 - e, "nm_per_amp": GEAR * K, "voltage_low_v": -U_MAX_V, "voltage_high_v": U_MAX_V}
    assert set(expected) == set(MotorConstants.names)
    for name, value in expected.items():
        field = consts[name]
        assert field.shape == (arm.nu,) and not field.flags.writeable, name
        np.testing.assert_allclose(field, value, rtol=1e-9, err_msg=name)
