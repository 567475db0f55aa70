"""Inputs a researcher scripting with the controllers and the core can give, refused by name before a run.

Each case once passed its check and gave NaN voltages, a silently diverged run or an untyped error.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State, check_state
from arm4dof.envs.core import BatchStepper, ReachTask
from arm4dof.errors import ControllerInputError, UsageError


@pytest.fixture(scope="module")
def robot(arm) -> Robot:
    return Robot(arm)


@pytest.mark.parametrize("option", ["q0_rad", "qd0_rad_s"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_given_start_that_is_not_finite_is_refused_by_name(arm, option, bad) -> None:
    value = np.zeros(4)
    value[1] = bad
    with pytest.raises(UsageError, match=f"{option} must be finite"):
        ReachTask(timestep_s=arm.opt.timestep, **{option: value})
    task = ReachTask(timestep_s=arm.opt.timestep, batch_size=2)
    with pytest.raises(UsageError, match=f"{option} must be finite"):
        task.set_members([1], start_m=(1.0, 1.0, 1.0), end_m=(1.2, 0.6, 1.1), duration_s=1.0, **{option: value})


@pytest.mark.parametrize("nthread", [float("nan"), 2.5, "2", True, None])
def test_a_batch_stepper_needs_an_integer_thread_count(arm, nthread) -> None:
    with pytest.raises(UsageError, match="nthread must be an integer"):
        BatchStepper(arm, 2, nthread=nthread)


def _criteria_with_a_weight() -> list[tuple[str, str]]:
    return [(name, option) for name in sorted(controllers.CONTROLLERS)
            for option in ("weight", "weights")
            if option in controllers.option_names(controllers.controller_class(name))]


@pytest.mark.parametrize("name, option", _criteria_with_a_weight())
@pytest.mark.parametrize("weight", [np.diag([1.0, 1.0, 1.0, 1e-17]), np.diag([1.0, 1.0, 1.0, 1e-19]),
                                    1e-120 * np.eye(4), 1e120 * np.eye(4)])
def test_a_numerically_singular_or_absurdly_scaled_weight_is_refused(robot, name, option, weight) -> None:
    """Such a W passes the Cholesky test, but the step's solves lose every digit (NaN voltages, measured)."""
    with pytest.raises(ControllerInputError, match="W "):
        controllers.make(name, robot, **{option: weight})


@pytest.mark.parametrize("name, option", _criteria_with_a_weight())
def test_a_well_conditioned_weight_of_any_sensible_scale_runs(robot, name, option) -> None:
    data = mujoco.MjData(robot.model)
    data.qpos[:] = [0.1, -0.2, 0.3, 0.4]
    mujoco.mj_forward(robot.model, data)
    state = State.from_data(robot, data)
    ref = controllers.Reference(state.tip_m.copy(), np.zeros((1, 3)), np.zeros((1, 3)))
    for weight in (np.diag([1.0, 1.0, 1.0, 1e-9]), 1e-6 * np.eye(4), 1e6 * np.eye(4)):
        assert np.isfinite(controllers.make(name, robot, **{option: weight})(state, ref).voltage_v).all()


@pytest.mark.parametrize("name, option", [("geometric", "difference"), ("extended_jacobian", "on_singular"),
                                          ("energy", "solver"), ("energy_regularised", "solver")])
@pytest.mark.parametrize("value", [np.array(["a", "b"]), np.array([1.0, 2.0]), None])
def test_a_named_choice_given_as_an_array_is_refused_by_name(robot, name, option, value) -> None:
    with pytest.raises(ControllerInputError, match=f"{option} must be one of"):
        controllers.make(name, robot, **{option: value})


@pytest.mark.parametrize("mass, message", [(lambda m: -m, "positive definite"), (lambda m: 0 * m, "positive definite"),
                                           (lambda m: m + np.triu(np.full_like(m, 0.5), 1), "symmetric")])
def test_check_state_refuses_a_mass_matrix_that_is_not_spd(robot, mass, message) -> None:
    """The energy criteria's solves factor M: a negative-definite one gave NaN voltages through check_state."""
    data = mujoco.MjData(robot.model)
    mujoco.mj_forward(robot.model, data)
    state = State.from_data(robot, data)
    with pytest.raises(ControllerInputError, match=f"state.mass must be {message}"):
        check_state(robot, state.replace(mass=mass(state.mass)))


@pytest.mark.parametrize("change, what", [(lambda m: setattr(m.opt, "timestep", 0.002), "timestep"),
                                          (lambda m: m.actuator_gear.__setitem__((0, 0), 2 * m.actuator_gear[0, 0]),
                                           "motor constants")])
def test_a_policy_built_for_a_model_of_other_timestep_or_motors_is_refused(arm, change, what) -> None:
    """Same (nv, nu), but its h D, lagged reference and motor inversion are another model's: a silent mis-control."""
    from arm4dof.assets import load_model
    from arm4dof.envs.core import DataStepper, Rollout

    other = load_model()
    change(other)
    policy = controllers.make("velocity", Robot(arm))
    with pytest.raises(UsageError, match=f"the policy was built for a model of other {what}"):
        Rollout(DataStepper(other), ReachTask(timestep_s=other.opt.timestep), policy)
    Rollout(DataStepper(load_model()), ReachTask(timestep_s=arm.opt.timestep), policy)  # an equal model is fine


def _damped(m) -> None:
    m.dof_damping[:] = 0.01


def _implicit(m) -> None:
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def _weaker(m) -> None:
    m.actuator_forcerange[0] /= 2


def _delayed(m) -> None:
    m.actuator_delay[0] = 0.002  # a Robot refuses it, so only a stepped model can have it


@pytest.mark.parametrize("change, what", [(_damped, "damping"), (_implicit, "integrator")])
def test_a_policy_built_for_a_model_of_other_damping_or_integrator_is_refused(arm, change, what) -> None:
    """Its h D (eq 53) is another model's: the rollout compared only timestep and motor constants."""
    from arm4dof.assets import load_model
    from arm4dof.envs.core import DataStepper, Rollout

    other = load_model()
    change(other)
    with pytest.raises(UsageError, match=f"^the policy was built for a model of other {what} than the stepper's"):
        Rollout(DataStepper(other), ReachTask(timestep_s=other.opt.timestep), controllers.make("velocity", Robot(arm)))


@pytest.mark.parametrize("kind", ["data", "batch"])
@pytest.mark.parametrize("change, what", [(_weaker, "motor constants"), (_damped, "damping"),
                                          (_implicit, "integrator"), (_delayed, "motor constants")])
def test_a_stepper_refuses_a_robot_of_other_motor_limits_damping_or_integrator(arm, kind, change, what) -> None:
    """The stepper's robot is the rollout's (its torque limits, h D): the stepper compared neither forcerange,
    actuator damping nor the integrator."""
    from arm4dof.assets import load_model
    from arm4dof.envs.core import DataStepper

    other = load_model()
    change(other)
    with pytest.raises(UsageError, match=f"^the robot was built for a model of other {what} than the stepper's"):
        DataStepper(other, Robot(arm)) if kind == "data" else BatchStepper(other, 2, nthread=1, robot=Robot(arm))


def _ranged(m) -> None:
    m.jnt_limited[1], m.jnt_range[1] = True, (-0.5, 0.5)


@pytest.mark.parametrize("policy_side", [True, False])
def test_a_robot_or_policy_of_other_joint_ranges_is_refused(arm, policy_side) -> None:
    """Its barrier and limit checks (eq 36's P) would plan for ranges the stepped model does not have: the
    same-arm check compared joints, motors and damping but not the ranges, which the robot reads too. The
    range of an unlimited joint is read by no one and may differ."""
    from arm4dof.assets import load_model
    from arm4dof.envs.core import DataStepper, Rollout

    other = load_model()
    _ranged(other)
    stepped, built = (arm, other) if policy_side else (other, arm)
    with pytest.raises(UsageError, match="^the policy was built for a model of other joint ranges than the "
                                         r"stepper's \(jnt_limited or jnt_range differ\)"):
        Rollout(DataStepper(stepped), ReachTask(timestep_s=arm.opt.timestep),
                controllers.make("velocity", Robot(built)))
    with pytest.raises(UsageError, match="^the robot was built for a model of other joint ranges"):
        DataStepper(stepped, Robot(built))
    unused = load_model()
    unused.jnt_range[1] = (-0.5, 0.5)  # jnt_limited stays False: no range
    Rollout(DataStepper(arm), ReachTask(timestep_s=arm.opt.timestep), controllers.make("velocity", Robot(unused)))


def test_an_active_mask_of_another_batch_is_refused_not_read_past_its_end(arm) -> None:
    """The kernels read ``active[s]`` for every simulation s: a shorter mask was read past its end."""
    from arm4dof.envs.core import Rollout

    rollout = Rollout(BatchStepper(arm, 3, nthread=1), ReachTask(timestep_s=arm.opt.timestep, batch_size=3),
                      controllers.make("velocity", Robot(arm)))
    rollout.start()
    rollout.control()
    with pytest.raises(ValueError, match="active must have 3 entries"):
        rollout.advance(np.array([True]))
    assert not rollout.step_count.any() and not rollout.stepper.fields["time"].any()  # refused before stepping
    with pytest.raises(ValueError, match="active must have 3 entries"):
        rollout.warnings_raised(np.array([True]))


@pytest.mark.parametrize("n_steps", [-1, 2.5, float("nan"), "3", True])
def test_a_run_length_that_is_not_an_integer_of_at_least_0_is_refused(arm, n_steps) -> None:
    from arm4dof.envs.core import DataStepper, Rollout

    rollout = Rollout(DataStepper(arm), ReachTask(timestep_s=arm.opt.timestep, duration_s=0.01),
                      controllers.make("velocity", Robot(arm)))
    with pytest.raises(UsageError, match="n_steps must be an integer"):
        rollout.run(n_steps)


@pytest.mark.parametrize("ids", [[3], [-1], np.array([True, False, True])])
def test_start_ids_outside_the_batch_or_a_mask_are_refused_by_name(arm, ids) -> None:
    from arm4dof.envs.core import Rollout

    rollout = Rollout(BatchStepper(arm, 3, nthread=1), ReachTask(timestep_s=arm.opt.timestep, batch_size=3),
                      controllers.make("velocity", Robot(arm)))
    with pytest.raises(UsageError, match="ids must be"):
        rollout.start(ids)


@pytest.mark.parametrize("path, message", [
    (None, "path must be a function"),
    (lambda t: (np.zeros(2), np.zeros(2), np.zeros(2)), r"path\(0\)'s x_m must be \(3,\)"),
    (lambda t: (np.zeros(3), np.zeros(3)), r"path\(0\) must return \(x, xd, xdd\)"),
    (lambda t: (np.full(3, np.nan), np.zeros(3), np.zeros(3)), r"path\(0\)'s x_m holds NaN"),
])
def test_a_path_task_checks_its_path_at_time_0(arm, path, message) -> None:
    """Else the first step raised numpy's broadcasting or unpacking error, or ran on NaN voltages."""
    from arm4dof.envs.core import PathTask

    with pytest.raises(UsageError, match=message):
        PathTask(path, timestep_s=arm.opt.timestep, duration_s=0.01)


def test_sinks_of_another_batch_are_refused_by_the_rollout_before_the_run(arm) -> None:
    """Else the first record raised the kernel's offsets error, or a trace's IndexError, mid-run."""
    from arm4dof.envs.core import MetricsSink, Rollout, TraceSink

    robot, h = Robot(arm), arm.opt.timestep
    for sink, message in ((MetricsSink.for_task(ReachTask(timestep_s=h, batch_size=2), robot), "metrics of 2"),
                          (TraceSink(robot, member=3), "member 3"), (TraceSink(robot, member=-1), "member -1")):
        with pytest.raises(UsageError, match=message):
            Rollout(BatchStepper(arm, 3, nthread=1), ReachTask(timestep_s=h, batch_size=3),
                    controllers.make("velocity", robot), sinks=[sink])
    with pytest.raises(UsageError, match="member must be an integer"):
        TraceSink(robot, member=1.5)


@pytest.mark.parametrize("kind", ["data", "batch"])
def test_a_stepper_refuses_a_robot_of_another_model(arm, arm7, kind) -> None:
    """The state kernel reads the model's arrays at the robot's indices: another arm's gave a malformed state."""
    from arm4dof.assets import load_model
    from arm4dof.envs.core import DataStepper

    def make(robot):
        return DataStepper(arm, robot) if kind == "data" else BatchStepper(arm, 2, nthread=1, robot=robot)

    slower = load_model()
    slower.opt.timestep = 0.002
    for robot in (Robot(arm7), Robot(slower), "H"):
        with pytest.raises(UsageError, match="robot"):
            make(robot)
    make(Robot(load_model()))  # an equal model's robot is fine
