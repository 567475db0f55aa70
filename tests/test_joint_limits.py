"""Joint limits: the barrier keeps every criterion inside the ranges, the clamp is a flagged last resort.

A limited joint also gets MuJoCo's own (soft) limit constraint, which stops a joint that reaches its
limit after a small penetration; the criteria do not model that force, so without the barrier the
joint enters the limit and the tip falls behind.

The truth is the model's own ``jnt_range``: the joints' trace is compared with it. The reach is one
that leaves the ranges without the barrier (shown in each case), so each test can fail.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.controllers.limits import VELOCITY_LIMIT_GAIN_PER_S, JointLimits, limit_cost, limit_gradient
from arm4dof.envs.core import DataStepper, ReachTask, Rollout, TraceSink
from arm4dof.errors import ControllerInputError
from arm4dof.experiments.limits_study import limited_arm7, run_case

CRITERIA = [c for c in controllers.CONTROLLERS if c != "extended_jacobian"]  # arm7 has no 4-row default synergy


def _run(model, name, **options):
    """arm7's default reach (limits_study.run_case: 0.2 m along (1, 1, -1)/sqrt 3 from keyframe "home")."""
    return run_case(model, False, name, **options)


def _margin(model: mujoco.MjModel, q: np.ndarray) -> float:
    """Least distance of a limited joint to its range over the trace [rad], from ``jnt_range`` directly."""
    out = np.inf
    for j in np.flatnonzero(model.jnt_limited):
        lo, hi = model.jnt_range[j]
        qj = q[:, model.jnt_qposadr[j]]
        out = min(out, float(np.min(qj - lo)), float(np.min(hi - qj)))
    return out


@pytest.mark.parametrize("name", CRITERIA)
def test_barrier_keeps_arm7_inside_its_ranges(name):
    model = limited_arm7()
    raw, raw_trace = _run(model, name, limit_gain=0.0, limit_clamp=False)
    held, held_trace = _run(model, name)
    # Without the barrier the criterion drives a joint into its limit: MuJoCo's soft limit constraint
    # lets it in a little and stops it, a force the criterion does not model, so the tip falls behind.
    assert _margin(model, raw_trace.q_rad) < 0, "the reach must leave the ranges without the barrier"
    assert raw["max_tip_error_m"] > 5e-3
    assert _margin(model, held_trace.q_rad) > 0.05
    assert held["min_limit_margin_rad"] == pytest.approx(_margin(model, held_trace.q_rad), abs=1e-12)
    # the torque-level criteria (eq 64) saturate arm7's drives for a few steps under the default push
    # (energy 6.5 mm, energy_regularised 3.1 mm); the others follow to < 1 mm
    assert held["limit_clamped_steps"] == 0 and held["max_tip_error_m"] < (1e-2 if "energy" in name else 1e-3)
    assert held["limit_violated_steps"] == 0 and raw["limit_violated_steps"] > 0


def test_extended_jacobian_barrier_on_paper_arm_with_a_limited_elbow():
    """J_EXT has no null space: the barrier moves the synergy rows (module docstring of the criterion).
    The paper's reach opens q3 to -21.7 deg under q4 = (2/3) q3; the range stops it at -0.26 rad."""
    from arm4dof.assets import model_path
    from arm4dof.assets.human_limits import with_joint_ranges

    model = with_joint_ranges(mujoco.MjSpec.from_file(str(model_path())), {"q3": (-0.26, 1.05)}).compile()
    robot = controllers.Robot(model)
    margins = {}
    for gain in (0.0, None):
        ctrl = controllers.make("extended_jacobian", robot, limit_clamp=False,
                                **({} if gain is None else {"limit_gain": gain}))
        task = ReachTask(timestep_s=model.opt.timestep)
        trace = TraceSink(robot)
        Rollout(DataStepper(model, robot), task, ctrl, sinks=[trace]).run()
        margins[gain] = _margin(model, trace.trace().q_rad)
    assert margins[0.0] < 0 < 0.04 < margins[None]


def test_clamp_fires_only_as_a_last_resort():
    model = limited_arm7()
    clamped, trace = _run(model, "geometric", limit_gain=0.0)
    assert clamped["limit_clamped_steps"] > 0
    assert _run(model, "geometric")[0]["limit_clamped_steps"] == 0
    # The clamp alone holds the ranges within what the saturated motors allow (a few mrad), far better
    # than nothing at all.
    unclamped = _margin(model, _run(model, "geometric", limit_gain=0.0, limit_clamp=False)[1].q_rad)
    assert _margin(model, trace.q_rad) > unclamped


def test_clamp_keeps_next_euler_step_inside():
    from arm4dof.controllers.limits import BRAKE_S, clamp_acceleration

    limits = JointLimits(low_rad=np.array([-1.0, -np.inf]), high_rad=np.array([1.0, np.inf]),
                         limited=np.array([True, False]))
    h = 1e-3
    q, qd = np.array([[0.99, 0.0]]), np.array([[0.8, 0.0]])
    no_motor = np.full((1, 2), np.inf)  # a_max unknown: only d / tau bounds the speed
    qdd, flag = clamp_acceleration(limits, q, qd, np.array([[100.0, 1e6]]), h, no_motor)
    assert flag[0] and qdd[0, 1] == 1e6
    qd_next = qd[0, 0] + h * qdd[0, 0]
    assert qd_next == pytest.approx((1.0 - 0.99) / BRAKE_S, rel=1e-12)  # closes the gap over BRAKE_S
    assert q[0, 0] + h * qd_next < 1.0
    same, flag = clamp_acceleration(limits, q, np.array([[0.1, 0.0]]), np.array([[-100.0, 0.0]]), h, no_motor)
    assert not flag[0] and same[0, 0] == -100.0
    back, flag = clamp_acceleration(limits, np.array([[1.01, 0.0]]), np.zeros((1, 2)), np.zeros((1, 2)), h,
                                    no_motor)
    assert flag[0] and back[0, 0] < 0  # past a limit: driven back


@pytest.mark.parametrize("decel", [3.0, 10.0])
def test_clamp_brakes_within_the_drives_deceleration(decel):
    """A joint coasting at 2 rad/s towards a limit 1 rad away, its criterion asking for no deceleration:
    with a_max the clamp stops it inside the range asking at most 2 a_max (v^2 = 2 a d, integrated here
    step by step, is the independent truth: 2 a_max at the switch to d / tau); with d / tau alone it waits and
    then asks for far more."""
    from arm4dof.controllers.limits import clamp_acceleration

    limits = JointLimits(low_rad=np.array([-1.0]), high_rad=np.array([1.0]), limited=np.array([True]))
    h = 1e-3
    peaks = []
    for a_max in (decel, np.inf):
        q, qd, peak = 0.0, 2.0, 0.0
        for _ in range(5000):
            qdd, _ = clamp_acceleration(limits, np.array([[q]]), np.array([[qd]]), np.zeros((1, 1)), h,
                                        np.array([[a_max]]))
            peak = max(peak, -qdd[0, 0])
            qd += h * qdd[0, 0]
            q += h * qd
            assert q < 1.0
        peaks.append(peak)
    # constant a_max while sqrt(2 a d) binds, then d / tau's exponential tail, which starts at 2 a_max
    assert 0.9 * decel <= peaks[0] <= 2.05 * decel and peaks[1] > 3.0 * peaks[0]


def test_gradient_matches_finite_difference_of_the_potential():
    lo, hi, d0 = np.array([-1.0, 0.2]), np.array([1.0, 2.0]), 0.3
    limited = np.array([True, True])

    def potential(q):
        d = 1.0 - np.abs(q - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
        return float(np.sum(np.where(d < d0, d / d0 - 1.0 - np.log(d / d0), 0.0)))

    for q in (np.array([0.9, 0.35]), np.array([-0.85, 1.9]), np.array([0.0, 1.1])):
        grad = np.empty(2)
        limit_gradient(q, lo, hi, limited, d0, grad)
        eps = 1e-7
        fd = [(potential(q + eps * e) - potential(q - eps * e)) / (2 * eps) for e in np.eye(2)]
        np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-9)


def test_unlimited_arm_has_no_cost_and_options_are_checked():
    from arm4dof.assets import load_model

    robot = controllers.Robot(load_model())
    assert not robot.limits.any and limit_cost(robot.limits, np.zeros((1, 4)), 1.0, 0.25) is None
    for bad in ({"limit_gain": -1.0}, {"limit_margin": 0.0}, {"limit_margin": 1.5}, {"limit_gain": float("nan")},
                {"limit_clamp": "yes"}):
        with pytest.raises(ControllerInputError, match="limit_"):
            controllers.make("velocity", robot, **bad)


def test_human_ranges_on_the_paper_arm_from_the_command_line(capsys):
    """``--joint-limits human``: the AAOS ranges are set (read back from the model), and the velocity
    criterion keeps q2 off its external-rotation limit, where the paper's start pose lies."""
    import json
    import math

    from arm4dof.assets.build import build_model
    from arm4dof.assets.human_limits import HUMAN_RANGES_DEG
    from arm4dof.experiments.cli import main

    model = build_model(joint_limits="human")
    for name, (lo, hi) in HUMAN_RANGES_DEG.items():
        j = model.joint(name).id
        assert model.jnt_limited[j] and model.jnt_range[j].tolist() == [math.radians(lo), math.radians(hi)]
    assert main(["run", "--controller", "velocity", "--joint-limits", "human", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["joint_limits"] == "human" and out["limit_clamped_steps"] == 0
    assert out["min_limit_margin_rad"] >= 0.0 and out["max_tip_error_m"] < 1e-3
    assert out["provenance"]["controller_options"]["limit_gain"] == VELOCITY_LIMIT_GAIN_PER_S


def test_barrier_push_does_not_scale_with_the_weight():
    """c = g diag(W) dP/dq: the velocity criterion's null-space velocity -(I - J_W^PI J) g dP/dq is the same for
    W and W / 100 (issue17a's c = g dP/dq was divided by W: a heavy W, e.g. reflected rotor inertia, silenced it)."""
    from arm4dof.controllers.state import State  # noqa: F401  (the criteria's state type)

    model = limited_arm7()
    robot = controllers.Robot(model)
    data = mujoco.MjData(model)
    data.qpos[:] = model.key_qpos[0]
    data.qpos[:] += [0.3, 0.0, 0.4, 0.0, 0.5, 0.0, 0.2]  # away from the planar (singular) home pose
    data.qpos[1] = 0.6  # j2 inside its barrier (range [-0.5, 0.62])
    mujoco.mj_forward(model, data)
    q = data.qpos[None, :].copy()
    grad = np.empty(7)
    limit_gradient(q[0], robot.limits.low_rad, robot.limits.high_rad, robot.limits.limited, 0.25, grad)
    jac = np.zeros((3, 7))
    mujoco.mj_jacSite(model, data, jac, None, robot.site_id)
    pinv, base = controllers.pseudoinverse.WeightedPinv(), np.diag([1.0, 2.0, 1.0, 3.0, 1.0, 2.0, 1.0])
    moves = []
    for scale in (1.0, 0.01):  # (the damped least squares' threshold is not scale-free: no damping here)
        cost = limit_cost(robot.limits, q, 1.5, 0.25, metric=scale * base)
        sol = pinv.solve(jac[None], scale * base, np.zeros((1, 3)), offset=cost)
        assert sol.damping[0] == 0.0
        moves.append(sol.x[0])
        old = pinv.solve(jac[None], scale * base, np.zeros((1, 3)), offset=1.5 * grad[None]).x[0]  # issue17a's c
    np.testing.assert_allclose(moves[1], moves[0], rtol=1e-9, atol=1e-12)
    assert np.abs(old).max() > 40 * np.abs(moves[0]).max()  # the old cost's push grew as 1/W (W / 100, diag 1-3)
    np.testing.assert_allclose(jac @ moves[0], 0.0, atol=1e-9)  # the tip stays
    assert grad[1] > 0 and moves[0][1] < 0  # pushed away from j2's upper limit


def test_limit_gain_has_a_numeric_default_a_campaign_can_sweep():
    import inspect

    from arm4dof.controllers.limits import ACCELERATION_LIMIT_GAIN_PER_S2
    from arm4dof.experiments.campaign.dataset import GAIN_OPTIONS
    from arm4dof.experiments.campaign.spec_values import gain_names

    for name in controllers.CONTROLLERS:
        cls = controllers.controller_class(name)
        default = next(c for c in cls.__mro__ if "limit_gain" in inspect.signature(c.__init__).parameters)
        value = inspect.signature(default.__init__).parameters["limit_gain"].default
        assert isinstance(value, float) and value == cls.LIMIT_GAIN and "limit_gain" in gain_names(name)
    assert controllers.controller_class("energy").LIMIT_GAIN == ACCELERATION_LIMIT_GAIN_PER_S2
    assert controllers.controller_class("velocity").LIMIT_GAIN == VELOCITY_LIMIT_GAIN_PER_S
    assert "limit_gain" in GAIN_OPTIONS


def test_model_s_is_floored_and_the_paper_arm_unchanged():
    from arm4dof.assets import model_path
    from arm4dof.controllers.weights import S_FLOOR, model_s

    arm7 = np.diag(model_s(controllers.Robot(mujoco.MjModel.from_xml_path("tests/models/arm7.xml"))))
    assert arm7.min() >= S_FLOOR * arm7.max() * (1 - 1e-12)  # the thin rod's 1e-12 kg m^2 was the minimum
    paper = np.diag(model_s(controllers.Robot(mujoco.MjModel.from_xml_path(str(model_path())))))
    np.testing.assert_allclose(paper, [8 / 3, 5 / 3, 4 / 3, 1 / 3], rtol=1e-9)  # thin rods, S_FLOOR inactive


def test_human_start_is_strictly_inside_on_eq_90s_start_point():
    from arm4dof.assets.build import build_model
    from arm4dof.controllers.limits import limit_margin_rad
    from arm4dof.envs.core.model_reach import START_INSIDE, model_reach
    from arm4dof.envs.core.trajectory import PAPER_START_M

    robot = controllers.Robot(build_model(joint_limits="human"))
    q0 = np.asarray(model_reach(robot, paper=True)["q0_rad"])
    span = (robot.limits.high_rad - robot.limits.low_rad).min()
    assert limit_margin_rad(robot.limits, q0[None])[0] >= START_INSIDE * span - 1e-12
    data = mujoco.MjData(robot.model)
    data.qpos[:] = q0
    mujoco.mj_kinematics(robot.model, data)
    np.testing.assert_allclose(data.site_xpos[robot.site_id], PAPER_START_M, atol=1e-9)


def test_a_run_past_a_limit_is_counted_and_warned(capsys, monkeypatch):
    """energy (eq 64 as printed) on the Panda's default reach leaves q7's range without the clamp (the
    CLI has no switch for it, so the test turns it off): the metrics count the samples past a limit and
    ``arm4dof run`` warns; with the clamp (the default) it stays inside and nothing is said."""
    from arm4dof.controllers.base import Controller
    from arm4dof.experiments.cli import main

    argv = ["run", "--model", "assets/panda.xml", "--controller", "energy", "--duration-s", "1"]
    assert main(argv) == 0
    assert "past its limit" not in capsys.readouterr().err
    monkeypatch.setattr(Controller, "_clamp", lambda self, state, res, torque: (torque, np.zeros(len(torque), bool)))
    assert main(argv) == 0
    assert "warning: a joint was past its limit" in capsys.readouterr().err


def test_site_none_is_refused_not_a_crash():
    from arm4dof.errors import ModelError

    with pytest.raises(ModelError, match="site must be"):
        controllers.Robot(limited_arm7(), site=None)


def test_the_limits_study_finds_arm7_from_any_working_directory(tmp_path, monkeypatch):
    """``python -m arm4dof.experiments.limits_study`` (README: Joint limits) reads arm7 from the checkout's
    ``tests/models``, not from a path relative to where it is started."""
    monkeypatch.chdir(tmp_path)
    assert limited_arm7().nv == 7
