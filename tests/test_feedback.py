"""The shared kernels of every criterion (tip feedback, eq 53, the motor inversion) against their formulas."""

from __future__ import annotations


import mujoco
import numpy as np
import pytest

from arm4dof.controllers.reference import Reference
from arm4dof.controllers.feedback import inverse_dynamics, task_commands
from arm4dof.controllers import _motor
from arm4dof.controllers.motor import command, torque_to_voltage
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State

B = 16


@pytest.fixture(scope="module")
def robot(arm) -> Robot:
    return Robot(arm)


@pytest.fixture(scope="module")
def state(robot) -> State:
    """B random states of the arm, stacked from MjData builds."""
    rng, data, states = np.random.default_rng(3), mujoco.MjData(robot.model), []
    for _ in range(B):
        data.qpos[:] = rng.uniform(-1.0, 1.0, robot.nv)
        data.qvel[:] = rng.uniform(-2.0, 2.0, robot.nv)
        data.act[:] = rng.uniform(-1.0, 1.0, robot.model.na)
        mujoco.mj_forward(robot.model, data)
        states.append(State.from_data(robot, data))
    return State(**{name: np.concatenate([getattr(s, name) for s in states]) for name in State.FIELDS})


def test_task_commands_are_the_feedback_laws(robot, state):
    rng, h = np.random.default_rng(4), robot.model.opt.timestep
    ref = Reference(*(rng.normal(size=(B, 3)) for _ in range(3)))
    kx, kd, kp = 50.0, 60.0, 900.0
    xd_cmd, xdd_cmd = task_commands(state, ref, h, kx=kx, kd=kd, kp=kp)
    lagged = ref.xd_m_s - 0.5 * h * ref.xdd_m_s2
    error, xd = ref.x_m - state.tip_m, np.einsum("bij,bj->bi", state.jac, state.qd)
    np.testing.assert_allclose(xd_cmd, lagged + kx * error, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(xdd_cmd, ref.xdd_m_s2 + kd * (lagged - xd) + kp * error, rtol=1e-12, atol=1e-12)


def test_inverse_dynamics_is_eq_53(robot, state):
    qdd = np.random.default_rng(5).normal(size=(B, robot.nv))
    expected = (np.einsum("bij,bj->bi", state.mass, qdd) + robot.model.opt.timestep * robot.implicit_damping * qdd
                + state.bias_nm - state.passive_nm)
    np.testing.assert_allclose(inverse_dynamics(robot, state, qdd), expected, rtol=1e-12, atol=1e-12)


def test_motor_inversion_is_the_closed_form_of_eqs_9_11(robot, state):
    """u = R (tau / (N K) - (1 - E) i) / E + K N qd, clipped; the torque then applied is N K i+."""
    tau = np.random.default_rng(6).normal(scale=40.0, size=(B, robot.nv))
    cmd = torque_to_voltage(robot, state, tau)
    r, k, n, e = robot.resistance_ohm, robot.motorconst, robot.gear, robot.current_gain
    limit = n * robot.force_limit_nm
    tau_lim = np.clip(tau, -limit, limit)
    u = r * (tau_lim / (n * k) - (1 - e) * state.current_a) / e + k * n * state.qd
    u_clip = np.clip(u, robot.ctrlrange_v[:, 0], robot.ctrlrange_v[:, 1])
    i_next = (1 - e) * state.current_a + e / r * (u_clip - k * n * state.qd)
    np.testing.assert_allclose(cmd.voltage_v, u_clip, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(cmd.torque_nm, np.clip(n * k * i_next, -limit, limit), rtol=1e-10, atol=1e-10)
    np.testing.assert_array_equal(cmd.saturated, (np.abs(u_clip - u) > 1e-12) | (tau_lim != tau))
    assert cmd.saturated.any() and not cmd.saturated.all()  # both branches are exercised


def test_one_pass_of_eq_53_and_the_inversion_is_the_two_steps_apart(robot, state):
    """command(): qdd* and Q_u of eq 53 for a joint reference with gains, then the voltages of Q_u, equal
    eq 53 computed from the formula and torque_to_voltage of it; without ``invert`` no motor fields."""
    rng, kv, kq = np.random.default_rng(7), 20.0, 100.0
    qdd_r, qd_r, q_r = (rng.normal(size=(B, robot.nv)) for _ in range(3))
    step = command(robot, state, qdd_r=qdd_r, qd_r=qd_r, q_r=q_r, kv=kv, kq=kq)
    qdd = qdd_r + kv * (qd_r - state.qd) + kq * (q_r - state.q)
    np.testing.assert_allclose(step.qdd_rad_s2, qdd, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(step.torque_cmd_nm, inverse_dynamics(robot, state, qdd), rtol=1e-12, atol=1e-10)
    apart = torque_to_voltage(robot, state, step.torque_cmd_nm)
    for name in ("voltage_v", "torque_nm", "saturated"):
        np.testing.assert_array_equal(getattr(step, name), getattr(apart, name))
    bare = command(robot, state, qdd_r=qdd_r, qd_r=qd_r, q_r=q_r, kv=kv, kq=kq, invert=False)
    np.testing.assert_array_equal(bare.torque_cmd_nm, step.torque_cmd_nm)
    assert bare.voltage_v.shape[0] == bare.torque_nm.shape[0] == bare.saturated.shape[0] == 0


def test_the_compiled_kernels_name_an_array_of_another_layout(robot, state):
    """A kernel reads its arrays as C-ordered float64: another layout, dtype or motor record is a TypeError
    naming the argument; the wrappers that take any array (task_commands, torque_to_voltage) copy it."""
    qdd_r = np.zeros((robot.nv, B)).T  # Fortran-ordered
    with pytest.raises(TypeError, match="qdd_r"):
        command(robot, state, qdd_r=qdd_r, qd_r=state.qd, q_r=state.q)
    with pytest.raises(TypeError, match="torque_in"):
        command(robot, state, torque_nm=np.zeros((B, robot.nv), dtype=np.float32))
    other = np.dtype([(name, np.float64) for name in reversed(robot.motor_constants.dtype.names)])
    with pytest.raises(TypeError, match="motors"):
        _motor.forward_motors(np.zeros((B, robot.gear.size)), state.buffer, 0, 0, robot.nv, robot.act_dof,
                              np.zeros(robot.gear.size, dtype=other))
    tau = np.random.default_rng(8).normal(size=(robot.nv, B)).T
    np.testing.assert_array_equal(torque_to_voltage(robot, state, tau).voltage_v,
                                  torque_to_voltage(robot, state, tau.copy()).voltage_v)
    ref = Reference(*(np.broadcast_to(np.array([0.1, 0.2, 0.3]), (B, 3)) for _ in range(3)))
    xd_cmd, _ = task_commands(state, ref, 0.002, kx=1.0)
    np.testing.assert_allclose(xd_cmd, ref.xd_m_s - 0.001 * ref.xdd_m_s2 + (ref.x_m - state.tip_m), rtol=1e-15)


@pytest.mark.parametrize("rows", [B - 1, 2 * B])
def test_command_refuses_arrays_of_another_batch_than_the_state(robot, state, rows):
    """One row per simulation of the state: more rows read other fields' floats as those members' state (every
    block is B members long), fewer return a shorter command without a word."""
    with pytest.raises(ValueError, match=rf"torque_in has {rows} rows for a state of {B} simulations"):
        command(robot, state, torque_nm=np.zeros((rows, robot.nv)))
    with pytest.raises(ValueError, match=rf"qdd_r has {rows} rows for a state of {B} simulations"):
        command(robot, state, qdd_r=np.zeros((rows, robot.nv)), qd_r=np.zeros((rows, robot.nv)),
                q_r=np.zeros((rows, robot.nv)), invert=False)
