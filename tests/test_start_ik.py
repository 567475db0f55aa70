"""The start's inverse kinematics (``solve_ik``) on points just inside the reach band, and its errors.

Truth: each near-bound target is the tip of a known q (MuJoCo's forward kinematics), so some q reaches it;
its distance from the base is checked to lie within 0.2 mm of the band's bound (``Robot.reach_range_m``).
Newton steps from qpos0 alone missed each of them (residuals 1e-7 to 5e-4 m). A model's default end point is
checked by solving for it and by running the reach.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from arm4dof.assets.build import ModelSource, build_model, task_site
from arm4dof.controllers import Robot
from arm4dof.controllers.pseudoinverse import WeightedPinv
from arm4dof.envs.core.model_reach import model_reach, require_reachable
from arm4dof.envs.core.start import UnreachableTargetError, outside_ranges, solve_ik, start_angles

#: (model, which bound, a q [rad] whose tip lies within 0.2 mm inside that bound of the reach band).
NEAR_BOUND = [
    ("assets/arm4dof.xml", "far", [1.916, 1.935, -2.355, -1.545]),
    ("assets/arm4dof.xml", "near", [2.339, -3.025, 0.786, -1.58]),
    ("tests/models/planar3.xml", "far", [1.916, 0.024, -0.024]),
    ("tests/models/arm7.xml", "far", [1.916, 0.027, 0.099, -0.02, -2.887, -0.011, -0.575]),
    ("assets/panda.xml", "far", [2.157, -1.698, 1.202, -0.501, 0.024, 2.675, -1.72]),
]


def _robot(path: str) -> Robot:
    model = build_model(path)
    return Robot(model, site=task_site(model))


def _tip(robot: Robot, q_rad) -> np.ndarray:
    data = mujoco.MjData(robot.model)
    data.qpos[:] = q_rad
    mujoco.mj_kinematics(robot.model, data)
    return data.site_xpos[robot.site_id].copy()


@pytest.mark.parametrize("path, bound, q_rad", NEAR_BOUND, ids=[f"{p.split('/')[-1]}-{b}" for p, b, _ in NEAR_BOUND])
def test_a_reachable_point_just_inside_the_band_is_solved(path, bound, q_rad):
    robot = _robot(path)
    target = _tip(robot, q_rad)
    near, far = robot.reach_range_m
    distance = float(np.linalg.norm(target - robot.base_m))
    assert 0.0 < (far - distance if bound == "far" else distance - near) < 2e-4
    q = solve_ik(robot, mujoco.MjData(robot.model), target)
    assert np.linalg.norm(_tip(robot, q) - target) <= 1e-9
    again = solve_ik(robot, mujoco.MjData(robot.model), target)
    np.testing.assert_array_equal(q, again)  # deterministic
    np.testing.assert_array_equal(start_angles(robot, target), q)  # and the memo keeps it


def test_a_point_newton_solves_gets_newtons_angles():
    """The first attempt is the plain Newton iteration from qpos0, bit for bit (the paper's start)."""
    robot = _robot("assets/arm4dof.xml")
    m, data, target = robot.model, mujoco.MjData(robot.model), np.array([1.0, 1.0, 1.0]) + 0.1
    q, jac = m.qpos0.copy(), np.zeros((3, m.nv))
    for _ in range(100):
        data.qpos[:] = q
        mujoco.mj_fwdPosition(m, data)
        err = target - data.site_xpos[robot.site_id]
        if np.linalg.norm(err) <= 1e-12:
            break
        mujoco.mj_jacSite(m, data, jac, None, robot.site_id)
        q = q + WeightedPinv().solve(jac[None], np.eye(m.nv), err[None]).x[0]
    np.testing.assert_array_equal(solve_ik(robot, mujoco.MjData(m), target), q)


def test_a_point_beyond_the_band_is_out_of_reach_with_its_distance():
    robot = _robot("assets/arm4dof.xml")
    with pytest.raises(UnreachableTargetError, match=r"^start point \[9.0, 9.0, 9.0\] m is out of reach: it is "
                                                     r"15.59 m from the base \[0.0, 0.0, 0.0\] m, and site 'H' "
                                                     r"stays 0.4142-2.414 m from it$"):
        solve_ik(robot, mujoco.MjData(robot.model), np.array([9.0, 9.0, 9.0]))


def test_a_point_inside_the_band_that_no_seed_reaches_says_so():
    """planar3 moves in the x-z plane: 0.1 m off it, inside the band, no q reaches the point."""
    robot = _robot("tests/models/planar3.xml")
    with pytest.raises(UnreachableTargetError, match=r"^start point \[0.8, 0.1, 0.3\] m: inverse kinematics found "
                                                     r"no joint angles that reach it from 33 seeds .*the tip came "
                                                     r"within 0.1 m of it. It is 0.8602 m from the base"):
        solve_ik(robot, mujoco.MjData(robot.model), np.array([0.8, 0.1, 0.3]))


def test_planar3s_default_end_point_is_reachable_and_run():
    """The default direction (1, 1, -1)/sqrt 3 leaves planar3's plane (and its 1.5 m); the default end stays
    0.2 m from the keyframe's tip, in the plane, and reached."""
    from arm4dof.experiments.reach import run_reach

    robot = _robot("tests/models/planar3.xml")
    reach = model_reach(robot, paper=False)
    start, end = np.array(reach["start_m"]), np.array(reach["end_m"])
    assert np.linalg.norm(end - start) == pytest.approx(0.2, abs=1e-15) and end[1] == 0.0
    require_reachable(robot, end)
    q = solve_ik(robot, mujoco.MjData(robot.model), end, seed_rad=reach["q0_rad"])
    assert np.linalg.norm(_tip(robot, q) - end) <= 1e-9
    run = run_reach("geometric", source=ModelSource(path="tests/models/planar3.xml"))
    assert run.summary["max_tip_error_m"] < 1e-4


def test_a_campaign_on_planar3_takes_the_reachable_default_end():
    import tomllib

    from arm4dof.experiments.campaign.spec import parse_spec

    spec = parse_spec(tomllib.loads('[campaign]\nmodel = "tests/models/planar3.xml"\n[sweep]\ncontroller = "geometric"\n'))
    reach = model_reach(_robot("tests/models/planar3.xml"), paper=False)
    assert [tuple(r.end_m) for r in spec.runs] == [reach["end_m"]] and reach["end_m"][1] == 0.0


@pytest.mark.parametrize("path, limits", [("assets/arm4dof.xml", "human"), ("assets/panda.xml", "model")])
def test_a_point_reached_inside_the_joint_ranges_gets_angles_inside_them(path, limits):
    """Tips of random q inside the ranges: Newton from qpos0 reaches most of them outside a range (the human ranges
    of the shipped arm, panda's own); the angles returned reach each point, inside every range."""
    model = build_model(path, joint_limits=limits)
    robot = Robot(model, site=task_site(model))
    lim, rng = robot.limits, np.random.default_rng(1)
    low, high = np.where(lim.limited, lim.low_rad, -np.pi), np.where(lim.limited, lim.high_rad, np.pi)
    for q_in in rng.uniform(low, high, (12, model.nv)):
        target = _tip(robot, q_in)
        q = solve_ik(robot, mujoco.MjData(model), target)
        assert np.linalg.norm(_tip(robot, q) - target) <= 1e-9
        assert not outside_ranges(robot, q).any(), (q_in, q)


@pytest.mark.parametrize("target", [(np.nan, 0.0, 0.0), (np.inf, 0.0, 0.0), (-np.inf, np.inf, 0.0)])
def test_a_target_that_is_not_finite_is_refused_not_solved_to_nan(target):
    """Newton's residual is NaN there, which no tolerance test rejects; the angles must not come back NaN."""
    robot = _robot("assets/arm4dof.xml")
    with np.errstate(invalid="ignore", over="ignore"), pytest.raises(UnreachableTargetError, match="not 3 finite"):
        solve_ik(robot, mujoco.MjData(robot.model), np.array(target))


def test_a_default_end_reached_only_outside_the_ranges_is_refused(tmp_path):
    """planar3 with every joint bending one way only (0 to 1 rad about y): the tip never rises above the base,
    so the default reach's end in its plane that IK reaches needs angles outside the ranges."""
    text = open("tests/models/planar3.xml", encoding="utf-8").read()
    for j in ("j1", "j2", "j3"):
        text = text.replace(f'<joint name="{j}"/>', f'<joint name="{j}" range="0 1"/>')
    path = tmp_path / "planar3_one_way.xml"
    path.write_text(text, encoding="utf-8")
    robot = Robot(build_model(path), site="H")
    assert robot.limits.limited.all()
    with pytest.raises(UnreachableTargetError, match=r"no default end point 0.2 m from the start is reached with the "
                                                     r"joints inside their ranges \(the tip reaches \[1.235569"):
        model_reach(robot, paper=False)
