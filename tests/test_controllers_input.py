"""Bad input gives a typed error (ControllerInputError, a ValueError) whose message names the problem."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.controllers.base import Reference
from arm4dof.controllers.errors import ControllerInputError
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State

NAMES = sorted(controllers.CONTROLLERS)


@pytest.fixture(scope="module")
def robot(arm) -> Robot:
    return Robot(arm)


@pytest.fixture(scope="module")
def state(robot) -> State:
    data = mujoco.MjData(robot.model)
    data.qpos[:] = [0.1, -0.2, 0.3, 0.4]
    data.qvel[:] = [0.1, 0.2, -0.1, 0.05]
    mujoco.mj_forward(robot.model, data)
    return State.from_data(robot, data)


@pytest.fixture(scope="module")
def ref(state) -> Reference:
    return Reference(state.tip_m.copy(), np.zeros((1, 3)), np.zeros((1, 3)))


def test_valid_input_runs(robot, state, ref):
    for name in NAMES:
        assert np.all(np.isfinite(controllers.make(name, robot)(state, ref).voltage_v))


def test_error_type_is_a_value_error():
    assert issubclass(ControllerInputError, ValueError)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("field", ["q", "qd", "mass", "jac", "jac_dot", "bias_nm", "passive_nm", "tip_m",
                                   "current_a"])
@pytest.mark.parametrize("name", NAMES)
def test_non_finite_state_is_refused_by_name(robot, state, ref, name, field, bad):
    value = getattr(state, field).copy()
    value.flat[0] = bad
    broken = dataclasses.replace(state, **{field: value})
    with pytest.raises(ControllerInputError, match=rf"state\.{field}\b.*NaN or inf"):
        controllers.make(name, robot)(broken, ref)


@pytest.mark.parametrize("field", ["x_m", "xd_m_s", "xdd_m_s2"])
@pytest.mark.parametrize("name", NAMES)
def test_non_finite_target_is_refused_by_name(robot, state, ref, name, field):
    value = getattr(ref, field).copy()
    value[0, 1] = np.nan
    with pytest.raises(ControllerInputError, match=rf"{field}.*NaN or inf"):
        controllers.make(name, robot)(state, dataclasses.replace(ref, **{field: value}))


@pytest.mark.parametrize("name", NAMES)
def test_wrong_target_shape(robot, state, ref, name):
    with pytest.raises(ControllerInputError, match=r"x_m must be \(3,\)"):
        controllers.make(name, robot)(state, dataclasses.replace(ref, x_m=np.zeros((1, 4))))
    with pytest.raises(ControllerInputError, match=r"xd_m_s"):
        controllers.make(name, robot)(state, dataclasses.replace(ref, xd_m_s=np.zeros((2, 3))))


@pytest.mark.parametrize("name", NAMES)
def test_wrong_state_shape(robot, state, ref, name):
    ctl = controllers.make(name, robot)
    short = dataclasses.replace(state, q=state.q[:, :3], qd=state.qd[:, :3])
    with pytest.raises(ControllerInputError, match=r"3 joints.*4"):
        ctl(short, ref)


@pytest.mark.parametrize("name", NAMES)
def test_wrong_jacobian_shape(robot, state, ref, name):
    with pytest.raises(ControllerInputError, match=r"jac"):
        controllers.make(name, robot)(dataclasses.replace(state, jac=state.jac[:, :2]), ref)


@pytest.mark.parametrize("weight, message", [
    (-np.eye(4), "positive definite"),
    (np.diag([1.0, 1.0, 1.0, 0.0]), "positive definite"),
    (np.eye(4) + np.triu(np.ones((4, 4)), 1), "symmetric"),
    (np.eye(3), r"\(4, 4\)"),
    (np.full((4, 4), np.nan), "NaN"),
])
@pytest.mark.parametrize("name, option", [("geometric", "weight"), ("velocity", "weights"),
                                          ("acceleration", "weights"), ("energy", "weight")])
def test_weight_that_is_not_spd(robot, name, option, weight, message):
    with pytest.raises(ControllerInputError, match=message) as info:
        controllers.make(name, robot, **{option: weight})
    assert "W" in str(info.value)


def test_unknown_weights_name(robot):
    with pytest.raises(ControllerInputError, match="unknown weights 'nope'"):
        controllers.make("velocity", robot, weights="nope")


def test_unknown_site(arm):
    with pytest.raises(ControllerInputError, match=r"unknown site 'nope'.*'H'"):
        Robot(arm, site="nope")


def test_unknown_controller_name(robot):
    with pytest.raises(ControllerInputError, match=r"unknown controller 'nope'.*velocity"):
        controllers.make("nope", robot)
