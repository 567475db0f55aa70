"""A criterion whose kernel ends the step itself (``ENDS_STEP``): eq 53 and the motor inversion in the same
compiled call as the resolution, against the general path (resolve, then ``motor.command``) and numpy."""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.assets.build import build_model
from arm4dof.controllers import base, motor
from arm4dof.controllers.reference import Reference
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State
from arm4dof.controllers.velocity import VelocityController, _velocity
from arm4dof.controllers.compiled import optional_rows
from arm4dof.envs.core import BatchStepper, DataStepper, ReachTask, Rollout, StartNoise

ENDING = ("velocity", "acceleration", "geometric", "energy", "energy_regularised", "extended_jacobian")
FIELDS = ("voltage_v", "torque_nm", "torque_cmd_nm", "q_ref_rad", "qd_ref_rad_s", "qdd_ref_rad_s2", "criterion",
          "damping", "saturated", "tip_error_m", "limit_clamped")


@pytest.fixture(scope="module")
def robot():
    return Robot(load_model())


def general(ctl):
    """The same controller, made to end its step the general way."""
    ctl.ENDS_STEP = False
    return ctl


def assert_same_results(one, other):
    """Every field of two ControlResults: both None, or equal arrays (shape and every bit)."""
    for field in FIELDS:
        mine, theirs = getattr(one, field), getattr(other, field)
        assert (mine is None) == (theirs is None), field
        if mine is not None:
            assert np.array_equal(mine, theirs), field


def empty_state(robot):
    """A state of no simulations (B = 0), and a (3,) reference."""
    n, na = robot.model.nv, robot.act_dof.size
    shapes = [(0,), (0, n), (0, n), (0, na), (0, n, n), (0, 3, n), (0, 3, n), (0, n), (0, n), (0, 3)]
    return State(*(np.zeros(shape) for shape in shapes)), base.Reference(np.zeros(3), np.zeros(3), np.zeros(3))


def rollout(robot, name, b):
    stepper = DataStepper(robot.model, robot) if b == 1 else BatchStepper(robot.model, b, nthread=1, robot=robot)
    task = ReachTask(timestep_s=robot.model.opt.timestep, batch_size=b)
    return Rollout(stepper, task, controllers.make(name, robot), noise=StartNoise(q_rad=0.1, qd_rad_s=0.5))


@pytest.mark.parametrize("b", [1, 7])
@pytest.mark.parametrize("name", ENDING)
def test_one_call_equals_the_general_path_bit_for_bit_along_a_reach(robot, name, b):
    run = rollout(robot, name, b)
    assert run.policy.ENDS_STEP
    twin = general(controllers.make(name, robot))  # fed the same states: geometric's own q_r moves alike
    run.start()
    for _ in range(60):
        record = run.control()
        other = twin(record.state, record.ref)
        assert_same_results(record.result, other)
        run.advance()
    assert not run.diverged.any()


@pytest.mark.parametrize("name", ENDING)
def test_the_step_is_eq_53_and_the_motor_model_recomputed_with_numpy(robot, name):
    run = rollout(robot, name, 5)
    run.start()
    for _ in range(20):
        run.control()
        run.advance()
    state, ref = run.observe()
    result = run.policy(state, ref)
    hd = robot.h_damping
    if name.startswith("energy"):  # its own torque; eq 74 gives the acceleration it realises
        qdd = result.qdd_ref_rad_s2
    else:
        track = name != "acceleration"
        kv, kq = (run.policy.kv, run.policy.kq) if track else (0.0, 0.0)
        qdd = result.qdd_ref_rad_s2 + kv * (result.qd_ref_rad_s - state.qd) + kq * (result.q_ref_rad - state.q)
    torque = np.einsum("bij,bj->bi", state.mass, qdd) + hd * qdd + state.bias_nm - state.passive_nm
    np.testing.assert_allclose(result.torque_cmd_nm, torque, rtol=1e-9, atol=1e-9)
    forward = motor.voltage_to_torque(robot, state, result.voltage_v)
    np.testing.assert_array_equal(forward.torque_nm, result.torque_nm)
    np.testing.assert_array_equal(result.tip_error_m, ref.x_m - state.tip_m)


def test_the_one_call_does_not_go_through_motor_command(robot, monkeypatch):
    run = rollout(robot, "velocity", 3)
    run.start()
    state, ref = run.observe()

    def refuse(*args, **kwargs):
        raise AssertionError("motor.command called")

    monkeypatch.setattr(base, "command", refuse)
    run.policy(state, ref)  # no second pass
    with pytest.raises(AssertionError, match="motor.command called"):
        general(run.policy)(state, ref)


@pytest.mark.parametrize("name", ENDING)
def test_on_a_limited_model_the_clamp_follows_the_one_call_as_it_follows_the_general_path(name, monkeypatch):
    """Arms driven hard at their upper limits: the clamp clips some members; the one call then inverts the
    motors again for the changed torques only (a second call), and every field is the general path's."""
    robot = Robot(build_model(joint_limits="human"))
    b, rng = 6, np.random.default_rng(3)
    stepper = BatchStepper(robot.model, b, nthread=1, robot=robot)
    hard = (np.arange(b) % 2 == 1)[:, None]  # odd members at their limits and moving on, even ones mid-range at rest
    middle = 0.5 * (robot.limits.low_rad + robot.limits.high_rad)
    q = np.where(hard, robot.limits.high_rad - rng.uniform(0.001, 0.05, (b, robot.nv)), middle)
    stepper.set_state(np.arange(b), q, rng.uniform(0.5, 3.0, (b, robot.nv)) * hard)
    state = stepper.state()
    ref = Reference(state.tip_m.copy(), np.zeros((b, 3)), np.zeros((b, 3)))  # hold the tips where they are
    calls = []
    real = base.command
    monkeypatch.setattr(base, "command", lambda *a, **k: calls.append(k) or real(*a, **k))
    one = controllers.make(name, robot)(state, ref)
    assert one.limit_clamped.any() and not one.limit_clamped.all()
    assert len(calls) == 1 and set(calls[0]) == {"torque_nm"}  # the clamp's re-inversion, nothing else
    other = general(controllers.make(name, robot))(state, ref)
    assert_same_results(one, other)


def test_a_subclass_with_its_own_resolution_is_not_bypassed(robot):
    class Scaled(VelocityController):
        def resolve(self, state, ref):
            res = super().resolve(state, ref)
            res.qdd_rad_s2 = 2.0 * res.qdd_rad_s2
            return res

    plain, scaled = VelocityController(robot), Scaled(robot)
    run = rollout(robot, "velocity", 2)
    run.start()
    state, ref = run.observe()
    np.testing.assert_array_equal(scaled(state, ref).qdd_ref_rad_s2, 2.0 * plain(state, ref).qdd_ref_rad_s2)


def test_the_paper_fixed_point_solver_ends_the_step_the_general_way(robot):
    assert controllers.make("energy", robot).ENDS_STEP
    assert not controllers.make("energy", robot, solver="sgn").ENDS_STEP


def test_a_malformed_drive_argument_is_refused_by_the_kernel(robot):
    ctl = VelocityController(robot)
    run = rollout(robot, "velocity", 2)
    run.start()
    state, ref = run.observe()
    args = (state.buffer, state.layout.offsets(2), *ref.broadcast(2).rows(), ctl.pinv.inverse_of(ctl.weight),
            ctl.weight, optional_rows(None), 0.0005, ctl.kx, ctl.pinv.threshold, ctl.pinv.max_damping)
    with pytest.raises(TypeError, match="drive must be the tuple"):
        _velocity.resolve(*args, (robot.h_damping, robot.act_dof))
    bad_dofs = np.array([0, 1, 2, 9], dtype=np.int64)
    with pytest.raises(ValueError, match=r"act_dof\[3\] = 9 is not a joint of 4"):
        _velocity.resolve(*args, (robot.h_damping, bad_dofs, robot.motor_constants, 1.0, 1.0))
    with pytest.raises(ValueError, match="h_damping has 3 entries for 4 joints"):
        _velocity.resolve(*args, (robot.h_damping[:3].copy(), robot.act_dof, robot.motor_constants, 1.0, 1.0))
    with pytest.raises(TypeError, match="MotorConstants"):
        _velocity.resolve(*args, (robot.h_damping, robot.act_dof, np.zeros(4), 1.0, 1.0))


def test_a_patched_resolution_is_not_bypassed(robot, monkeypatch):
    run = rollout(robot, "acceleration", 2)
    run.start()
    state, ref = run.observe()
    want = run.policy(state, ref).qdd_ref_rad_s2
    original = type(run.policy).resolve

    def doubled(self, state, ref):
        res = original(self, state, ref)
        res.qdd_rad_s2 = 2.0 * res.qdd_rad_s2
        return res

    monkeypatch.setattr(type(run.policy), "resolve", doubled)
    np.testing.assert_array_equal(run.policy(state, ref).qdd_ref_rad_s2, 2.0 * want)


def test_a_resolution_patched_on_the_instance_is_not_bypassed(robot):
    run = rollout(robot, "velocity", 2)
    run.start()
    state, ref = run.observe()
    want, original = run.policy(state, ref).qdd_ref_rad_s2, run.policy.resolve

    def doubled(state, ref):
        res = original(state, ref)
        res.qdd_rad_s2 = 2.0 * res.qdd_rad_s2
        return res

    run.policy.resolve = doubled
    np.testing.assert_array_equal(run.policy(state, ref).qdd_ref_rad_s2, 2.0 * want)


def test_a_solver_changed_after_construction_is_the_one_that_runs(robot):
    run = rollout(robot, "energy", 2)
    run.start()
    state, ref = run.observe()
    ctl = run.policy
    ctl.solver = "sgn"
    ctl(state, ref)
    assert not ctl.ENDS_STEP and ctl.sgn_steps > 0  # the fixed point ran and counted its step
    ctl.solver = "exact"
    assert ctl.ENDS_STEP
    with pytest.raises(controllers.ControllerInputError, match="solver must be one of"):
        ctl.solver = "newton"


@pytest.mark.parametrize("name", ENDING)
def test_an_empty_batch_ends_its_step_alike_on_both_paths(robot, name):
    state, ref = empty_state(robot)
    one, other = controllers.make(name, robot)(state, ref), general(controllers.make(name, robot))(state, ref)
    assert_same_results(one, other)
    assert all(getattr(one, field) is None or getattr(one, field).shape[0] == 0 for field in FIELDS)


def test_a_subclass_saying_ends_step_with_only_its_own_resolve_is_not_bypassed(robot):
    class Mine(VelocityController):
        ENDS_STEP = True  # as the parent says, but the kernel call (_resolve) is the parent's, not this resolve

        def resolve(self, state, ref):
            res = super().resolve(state, ref)
            res.qdd_rad_s2 = 2.0 * res.qdd_rad_s2
            return res

    run = rollout(robot, "velocity", 2)
    run.start()
    state, ref = run.observe()
    want = VelocityController(robot)(state, ref).qdd_ref_rad_s2
    np.testing.assert_array_equal(Mine(robot)(state, ref).qdd_ref_rad_s2, 2.0 * want)


def test_a_damped_singular_extended_jacobian_member_ends_its_step_as_the_general_path(robot):
    """Member 0 has det J_EXT = 0 (ratio 1 at q = 0): the kernel runs twice, the second time damped, and the
    one call's end of the step comes from that second call."""
    from arm4dof.controllers.synergy_constraint import finger_coupling

    coupling = finger_coupling(4, leader=2, follower=3, ratio=1.0)
    stepper = BatchStepper(robot.model, 2, nthread=1, robot=robot)
    stepper.set_state(np.arange(2), np.array([[0.0] * 4, [0.1, -0.2, 0.3, 0.3]]), np.zeros((2, 4)))
    state = stepper.state()
    ref = Reference(*(np.random.default_rng(4).normal(0.0, s, (2, 3)) for s in (0.3, 0.5, 2.0)))
    one = controllers.make("extended_jacobian", robot, constraint=coupling, on_singular="damp")(state, ref)
    other = general(controllers.make("extended_jacobian", robot, constraint=coupling, on_singular="damp"))(state, ref)
    assert one.damping[0] > 0 and one.damping[1] == 0
    assert_same_results(one, other)


def test_an_empty_batch_with_a_callable_synergy_ends_its_step_on_both_paths(robot):
    """A callable constraint's f has no rows for B = 0, which the kernel read as 'f = A q - b' and asked for b."""
    def bent(q):
        jf = np.zeros((q.shape[0], 1, 4))
        jf[:, 0, 3], jf[:, 0, 2] = 1.0, -0.5 * np.cos(q[:, 2])
        return q[:, 3:] - 0.5 * np.sin(q[:, 2:3]), jf

    n, na = robot.model.nv, robot.act_dof.size
    state, ref = empty_state(robot)
    for ctl in (controllers.make("extended_jacobian", robot, constraint=bent),
                general(controllers.make("extended_jacobian", robot, constraint=bent))):
        result = ctl(state, ref)
        assert result.voltage_v.shape == (0, na) and result.qdd_ref_rad_s2.shape == (0, n)
        assert ctl.start_velocity(state, ref).shape == (0, n)
