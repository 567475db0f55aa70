"""Bad input gives a typed error (ControllerInputError, a ValueError) whose message names the problem.

Input is checked where it enters: the constructors (gains, weights, synergy constraints),
``Reference.of`` and ``check_state``. The control step itself trusts its inputs.
"""

from __future__ import annotations

import dataclasses
import inspect
import json

import mujoco
import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.controllers.errors import ControllerInputError
from arm4dof.controllers.reference import Reference
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State, check_state
from arm4dof.errors import ModelError

NAMES = sorted(controllers.CONTROLLERS)
#: The gains (non-negative numbers) each criterion takes, its base's included.
BASE_GAINS = ["kq", "kv"]
GAINS = {"geometric": BASE_GAINS, "velocity": BASE_GAINS + ["kx"],
         "acceleration": BASE_GAINS + ["kp", "kd", "null_damping"],
         "energy": BASE_GAINS + ["kp", "kd", "regularisation", "null_damping"],
         "energy_regularised": BASE_GAINS + ["kp", "kd", "regularisation", "null_damping"],
         "extended_jacobian": BASE_GAINS + ["kx", "kf", "det_tol"]}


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
@pytest.mark.parametrize("field", ["time_s", "q", "qd", "mass", "jac", "jac_dot", "bias_nm", "passive_nm", "tip_m",
                                   "current_a"])
def test_non_finite_state_is_refused_by_name(robot, state, field, bad):
    value = getattr(state, field).copy()
    value.flat[0] = bad
    broken = state.replace(**{field: value})
    with pytest.raises(ControllerInputError, match=rf"state\.{field}\b.*NaN or inf"):
        check_state(robot, broken)


def test_a_good_state_passes_unchanged(robot, state):
    assert check_state(robot, state) is state


@pytest.mark.parametrize("field", ["x_m", "xd_m_s", "xdd_m_s2"])
def test_non_finite_target_is_refused_by_name(state, ref, field):
    value = getattr(ref, field).copy()
    value[0, 1] = np.nan
    with pytest.raises(ControllerInputError, match=rf"{field}.*NaN or inf"):
        Reference.of(**{**dataclasses.asdict(ref), field: value}, batch=state.batch_size)


def test_wrong_target_shape(state, ref):
    with pytest.raises(ControllerInputError, match=r"x_m must be \(3,\)"):
        Reference.of(np.zeros((1, 4)), ref.xd_m_s, ref.xdd_m_s2, batch=state.batch_size)
    with pytest.raises(ControllerInputError, match=r"xd_m_s"):
        Reference.of(ref.x_m, np.zeros((2, 3)), ref.xdd_m_s2, batch=state.batch_size)


@pytest.mark.parametrize("name", NAMES)
def test_a_reference_of_another_batch_is_refused_by_name(robot, state, ref, name):
    """A reference for 2 simulations given straight to a controller stepping 3 names its field and both batches
    (it was numpy's broadcast error)."""
    states = State(*(np.repeat(getattr(state, f), 3, axis=0) for f in State.FIELDS))
    wrong = Reference(np.repeat(ref.x_m, 2, axis=0), np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ControllerInputError, match=r"reference x_m must be \(3,\) or \(3, 3\) for 3 simulations, "
                                                   r"got \(2, 3\)"):
        controllers.make(name, robot)(states, wrong)


def test_a_3_vector_target_is_broadcast(state, ref):
    checked = Reference.of(ref.x_m[0], [0, 0, 0], ref.xdd_m_s2[0], batch=3)
    assert all(v.shape == (3, 3) and v.dtype == float for v in dataclasses.asdict(checked).values())


def test_wrong_state_shape(robot, state):
    short = state.replace(q=state.q[:, :3], qd=state.qd[:, :3])
    with pytest.raises(ControllerInputError, match=r"3 joints.*4"):
        check_state(robot, short)
    with pytest.raises(ControllerInputError, match=r"state\.qd must have shape \(1, 4\)"):
        check_state(robot, state.replace(qd=np.zeros((2, 4))))


def test_wrong_jacobian_shape(robot, state):
    with pytest.raises(ControllerInputError, match=r"state\.jac must have shape"):
        check_state(robot, state.replace(jac=state.jac[:, :2]))


@pytest.mark.parametrize("value", [-1.0, np.nan, np.inf, "fast"])
@pytest.mark.parametrize("name, gain", [(name, gain) for name in NAMES for gain in GAINS[name]])
def test_bad_gain_is_refused_by_name(robot, name, gain, value):
    with pytest.raises(ControllerInputError, match=rf"^{gain} must be"):
        controllers.make(name, robot, **{gain: value})


@pytest.mark.parametrize("option", ["sr_threshold", "sr_max_damping"])
def test_damping_options_must_be_positive(robot, option):
    with pytest.raises(ControllerInputError, match=rf"^{option} must be finite and > 0"):
        controllers.make("velocity", robot, **{option: 0.0})


@pytest.mark.parametrize("name", ["velocity", "acceleration", "energy"])
def test_wrong_w_shape(robot, name):
    with pytest.raises(ControllerInputError, match=r"w must have shape \(4,\)"):
        controllers.make(name, robot, w=np.ones(3))


def test_bad_synergy_constraint(robot):
    with pytest.raises(ControllerInputError, match=r"synergy matrix must be \(1, 4\)"):
        controllers.make("extended_jacobian", robot, constraint={"matrix": np.ones((2, 4)), "offset": [0.0, 0.0]})
    with pytest.raises(ControllerInputError, match=r"constraint must give f \(B, 1\)"):
        controllers.make("extended_jacobian", robot, constraint=lambda q: (q, q[:, None]))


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
    with pytest.raises(ModelError, match=r"unknown site 'nope'.*'H'"):
        Robot(arm, site="nope")


def test_unknown_controller_name(robot):
    with pytest.raises(ControllerInputError, match=r"unknown controller 'nope'.*velocity"):
        controllers.make("nope", robot)


def _init_keywords(cls: type) -> set[str]:
    """Keyword parameters of every ``__init__`` in the class's chain, without ``robot`` and ``**kwargs``."""
    kinds = (inspect.Parameter.KEYWORD_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    out = set()
    for klass in cls.__mro__[:-1]:  # not object
        if "__init__" in vars(klass):
            params = inspect.signature(klass.__init__).parameters.values()
            out |= {p.name for p in params if p.kind in kinds and p.name not in ("self", "robot")}
    return out


def _changed(options: dict) -> dict:
    """Every float option of ``options`` times 1.5, ``w`` to 1, 2, ...: no default left."""
    out = {k: 1.5 * v for k, v in options.items() if isinstance(v, float)}
    if "w" in options:
        out["w"] = [float(i + 1) for i in range(len(options["w"]))]
    return out


@pytest.mark.parametrize("name", NAMES)
def test_options_hold_exactly_the_constructor_keywords(robot, name):
    options = controllers.make(name, robot).options()
    assert options["name"] == name
    assert set(options) - {"name"} == _init_keywords(controllers.controller_class(name))


@pytest.mark.parametrize("name", NAMES)
def test_options_round_trip_through_json_to_the_same_controller(robot, state, ref, name):
    custom = _changed(controllers.make(name, robot).options())
    ctl = controllers.make(name, robot, **custom)
    options = ctl.options()
    assert {key: options[key] for key in custom} == custom
    again = controllers.make(robot=robot, **json.loads(json.dumps(options)))
    assert again.options() == options
    np.testing.assert_array_equal(again(state, ref).voltage_v, ctl(state, ref).voltage_v)


@pytest.mark.parametrize("name, option", [("velocity", "weights"), ("acceleration", "weights")])
def test_options_give_the_weights_as_chosen(robot, name, option):
    assert controllers.make(name, robot).options()[option] == "model"
    assert controllers.make(name, robot, weights="paper").options()[option] == "paper"
    explicit = np.diag([1.0, 2.0, 3.0, 4.0])
    assert controllers.make(name, robot, weights=explicit).options()[option] == explicit.tolist()


def test_options_give_the_synergy_constraint(robot):
    options = controllers.make("extended_jacobian", robot).options()
    assert options["constraint"] == {"matrix": [[0.0, 0.0, -2.0 / 3.0, 1.0]], "offset": [0.0]}


@pytest.mark.parametrize("name", ["velocity", "acceleration", "energy"])
def test_a_w_whose_square_overflows_is_refused_by_name(robot, name):
    with pytest.raises(ControllerInputError, match=r"w = \[1e\+200, .*\] is too large: w w\^T overflows"):
        controllers.make(name, robot, w=[1e200] * 4)


def test_non_finite_index_is_plain_numbers():
    from arm4dof.controllers.errors import check_finite

    with pytest.raises(ControllerInputError, match=r"first at index \(1, 0\)\)$"):
        check_finite("W", [[1.0, 2.0], [np.inf, 1.0]])


@pytest.mark.parametrize("option", ["foo", "kX"])
def test_an_unknown_option_names_the_controller_and_its_options(robot, option):
    with pytest.raises(ControllerInputError, match=rf"^controller 'velocity' has no option '{option}'; "
                                                   r"its options are .*\bkx\b.*\blimit_clamp\b"):
        controllers.make("velocity", robot, **{option: 1})


@pytest.mark.parametrize("value", ["50", True, np.bool_(True), b"5"])
def test_a_gain_given_as_a_string_or_a_bool_is_refused(robot, value):
    with pytest.raises(ControllerInputError, match=r"^kx must be a number, got"):
        controllers.make("velocity", robot, kx=value)


@pytest.mark.parametrize("constraint, message", [
    ("nope", r"^constraint must be a function q -> \(f, df/dq\) or .*got str"),
    (np.ones((3, 4)), r"^constraint must be a function .*got ndarray"),
    ({"matrix": [[1.0, 2.0]]}, r"^constraint as a mapping needs the keys 'matrix'.*'offset'.*got \['matrix'\]"),
    ({"matrix": None, "offset": [0.0]}, r"^synergy matrix must be an array of numbers, got None"),
])
def test_a_constraint_that_is_neither_a_function_nor_a_synergy_is_refused(robot, constraint, message):
    with pytest.raises(ControllerInputError, match=message):
        controllers.make("extended_jacobian", robot, constraint=constraint)


def test_a_controller_needs_a_robot_not_a_model(arm):
    with pytest.raises(ControllerInputError, match=r"^robot must be an arm4dof.controllers.Robot, got NoneType"):
        controllers.make("velocity", None)
    with pytest.raises(ControllerInputError, match=r"got MjModel: wrap it as arm4dof.controllers.Robot\(model\)"):
        controllers.make("velocity", arm)


@pytest.mark.parametrize("model", [None, "assets/arm4dof.xml"])
def test_a_robot_needs_a_compiled_model(model):
    with pytest.raises(ModelError, match=r"^Robot needs a compiled mujoco.MjModel, got .*load_model\(path\)"):
        Robot(model)


@pytest.mark.parametrize("q, got", [(np.zeros(4), r"\(4,\)"), (np.zeros((1, 4, 1)), r"\(1, 4, 1\)"),
                                    (np.zeros((0, 4)), r"\(0, 4\)"), (None, r"\(\)")])
def test_a_state_q_of_the_wrong_rank_names_q_and_the_shape_wanted(robot, state, q, got):
    with pytest.raises(ControllerInputError, match=rf"^state\.q must have shape \(B, 4\) .*got {got}$"):
        check_state(robot, state.replace(q=q))


def test_a_state_field_given_as_none_names_the_field_and_its_shape(robot, state):
    with pytest.raises(ControllerInputError, match=r"^state\.qd must have shape \(1, 4\) .*got \(\)$"):
        check_state(robot, state.replace(qd=None))


def test_check_state_refuses_what_is_not_a_state(robot, state):
    with pytest.raises(ControllerInputError, match=r"^state must be an arm4dof.controllers.State, got dict"):
        check_state(robot, {name: getattr(state, name) for name in State.FIELDS})


def test_a_reference_field_given_as_none_is_named(state):
    with pytest.raises(ControllerInputError, match=r"^reference x_m must be an array of numbers, got None"):
        Reference.of(None, np.zeros(3), np.zeros(3), batch=1)


@pytest.mark.parametrize("batch", [0, -1, "2", 1.0, True])
def test_a_reference_batch_must_be_a_positive_integer(batch):
    with pytest.raises(ControllerInputError, match=r"^reference batch must be an integer >= 1, got"):
        Reference.of(np.ones(3), np.zeros(3), np.zeros(3), batch=batch)
