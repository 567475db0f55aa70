"""The criteria against truth computed in the tests (``paper_truth``), not by the project.

- J and dJ/dt from the exact derivatives of eq 89, against ``mj_jacSite``/``mj_jacDot`` and State.
- The reach of eqs 90-91 by hand, against HumanLikeReach.
- W from eqs 96-97 as printed and from the thin-rod formula, against the W the controllers use
  and the S and W that ``arm4dof model`` reports.
- q(T) of the closed-loop MuJoCo runs against RK4 integrations of the criteria's kinematic
  resolutions (eq 50 for velocity, eq 63 plus null-space damping for acceleration), both S.
- Eq 52's null-space term against a finite difference of J_W^PI xd along the motion, and the
  acceleration criterion's damping term against a KKT solve of its own criterion.

Measured differences (model S / paper S): velocity q(T) 9.8e-6 / 1.7e-5 rad, acceleration
q(T) 1.4e-5 / 2.0e-5 rad, against the 1e-4 rad the issue asks for.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import paper_truth as pt
from arm4dof import controllers
from arm4dof.assets import model_path
from arm4dof.controllers.reference import Reference
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State
from arm4dof.envs.core.trajectory import HumanLikeReach
from arm4dof.experiments.model_facts import model_facts
from arm4dof.experiments.reach import run_reach

#: q(T) of a closed-loop run against the RK4 of its kinematic resolution [rad] (issue 13, item 7).
Q_FINAL_TOL_RAD = 1e-4
#: RK4 steps over T = 1 s: 200 and 100 steps agree to 2e-9 rad (velocity) and 1.5e-7 rad (acceleration).
RK4_STEPS = 200
#: S of each weight name, built in the tests.
TRUE_S = {"model": pt.thin_rod_s(), "paper": pt.S_EQ96}


def _state(robot: Robot, q: np.ndarray, qd: np.ndarray) -> State:
    data = mujoco.MjData(robot.model)
    data.qpos[:], data.qvel[:] = q, qd
    mujoco.mj_forward(robot.model, data)
    return State.from_data(robot, data)


def test_jacobian_of_eq89_is_mujocos_and_the_states(arm):
    robot, rng, worst = Robot(arm), np.random.default_rng(7), np.zeros(3)
    for _ in range(50):
        q, qd = rng.uniform(-np.pi, np.pi, 4), rng.normal(0.0, 2.0, 4)
        state = _state(robot, q, qd)
        jac = np.zeros((3, 4))
        data = mujoco.MjData(arm)
        data.qpos[:] = q
        mujoco.mj_forward(arm, data)
        mujoco.mj_jacSite(arm, data, jac, None, robot.site_id)
        worst = np.maximum(worst, [np.abs(state.tip_m[0] - pt.tip(q)).max(),
                                   max(np.abs(state.jac[0] - pt.jacobian(q)).max(), np.abs(jac - pt.jacobian(q)).max()),
                                   np.abs(state.jac_dot[0] - pt.jacobian_dot(q, qd)).max()])
    assert np.all(worst < 1e-12), worst  # measured: about 1e-15 each


def test_jacobian_of_eq89_is_its_finite_difference():
    """Guard for the truth itself: the monomial derivatives against central differences of eq 89."""
    rng, h = np.random.default_rng(3), 1e-6
    for q in rng.uniform(-np.pi, np.pi, (20, 4)):
        fd = np.column_stack([(pt.tip(q + e) - pt.tip(q - e)) / (2 * h) for e in np.eye(4) * h])
        np.testing.assert_allclose(pt.jacobian(q), fd, atol=1e-8)
        qd = rng.normal(size=4)
        fd_dot = (pt.jacobian(q + h * qd) - pt.jacobian(q - h * qd)) / (2 * h)
        np.testing.assert_allclose(pt.jacobian_dot(q, qd), fd_dot, atol=1e-8)


@pytest.mark.parametrize("duration_s", [1.0, 0.7])
def test_reach_of_eqs90_91_is_human_like_reach(duration_s):
    h = 1e-6
    for t in np.linspace(0.0, duration_s, 11):
        mine, project = pt.reach(t, duration_s), HumanLikeReach(duration_s=duration_s)(t)
        for a, b in zip(mine, project):
            np.testing.assert_allclose(b, a, atol=1e-12)
        if 0 < t < duration_s:  # the hand derivatives are the derivatives
            for k in (0, 1):
                fd = (pt.reach(t + h, duration_s)[k] - pt.reach(t - h, duration_s)[k]) / (2 * h)
                np.testing.assert_allclose(pt.reach(t, duration_s)[k + 1], fd, atol=1e-7)
    np.testing.assert_allclose(pt.reach(0.0, duration_s)[0], pt.X0_M, atol=1e-15)
    np.testing.assert_allclose(pt.reach(duration_s, duration_s)[0], pt.XK_M, atol=1e-14)
    np.testing.assert_allclose(pt.reach(duration_s, duration_s)[1], 0.0, atol=1e-13)  # v(T) = 0


@pytest.mark.parametrize("name", ["velocity", "acceleration"])
@pytest.mark.parametrize("weights", ["model", "paper"])
def test_controller_w_is_eqs96_97_or_the_thin_rods(arm, name, weights):
    weight = controllers.make(name, Robot(arm), weights=weights).weight
    truth = pt.W_EQ97 if weights == "paper" else pt.synergy_w(TRUE_S[weights])
    err = np.abs(weight - truth).max()
    # The model's rods carry 1e-12 kg m^2 about their own axis (MuJoCo refuses zero): a22 sees it.
    assert err < (1e-15 if weights == "paper" else 1e-11), f"{name} W ({weights}) is {err:.3e} kg m^2 off"


def test_arm4dof_model_reports_the_w_the_controllers_use(arm):
    facts = model_facts(arm, path=model_path())
    np.testing.assert_allclose(np.diag(facts["S_model_kg_m2"]), pt.thin_rod_s(), atol=1e-11)
    np.testing.assert_allclose(facts["S_paper_kg_m2"], np.diag(pt.S_EQ96), atol=1e-15)
    for weights in ("model", "paper"):
        used = controllers.make("velocity", Robot(arm), weights=weights).weight
        err = np.abs(facts[f"W_{weights}_kg_m2"] - used).max()
        assert err < 1e-14, f"arm4dof model reports a W ({weights}) {err:.3e} kg m^2 from the controllers'"


@pytest.fixture(scope="module")
def rk4_velocity() -> dict[str, np.ndarray]:
    return {k: pt.velocity_q_final(pt.synergy_w(s), RK4_STEPS) for k, s in TRUE_S.items()}


def test_rk4_truth_ends_at_the_reach_end(rk4_velocity):
    """Guard for the truth: the integrated path really performs eq 90, and the two S differ by far
    more than the tolerance (so the q(T) tests can tell them apart)."""
    for q in rk4_velocity.values():
        np.testing.assert_allclose(pt.tip(q), pt.XK_M, atol=1e-8)
    assert np.abs(rk4_velocity["model"] - rk4_velocity["paper"]).max() > 50 * Q_FINAL_TOL_RAD


@pytest.mark.parametrize("weights", ["model", "paper"])
def test_velocity_q_final_is_the_rk4_of_eq50(rk4_velocity, weights):
    q_final = np.array(run_reach("velocity", weights=weights).q_final_rad)
    err = np.abs(q_final - rk4_velocity[weights]).max()
    assert err < Q_FINAL_TOL_RAD, f"velocity q(T) with S={weights} differs from RK4 by {err:.3e} rad"


@pytest.mark.parametrize("weights", ["model", "paper"])
def test_acceleration_q_final_is_the_rk4_of_eq63(arm, weights):
    ctl = controllers.make("acceleration", Robot(arm), weights=weights)
    truth = pt.acceleration_q_final(pt.synergy_w(TRUE_S[weights]), ctl.null_damping, RK4_STEPS)
    np.testing.assert_allclose(pt.tip(truth), pt.XK_M, atol=1e-8)
    q_final = np.array(run_reach("acceleration", weights=weights).q_final_rad)
    err = np.abs(q_final - truth).max()
    assert err < Q_FINAL_TOL_RAD, f"acceleration q(T) with S={weights} differs from RK4 by {err:.3e} rad"


def _states_along_motions(robot: Robot, count: int, seed: int):
    """``(t, q, qd, state, ref)`` at random q (sigma_min(J) >= 0.3 m), moving on the reach's velocity at t: qd = J_W^PI xd(t),
    the tip on the reference, and the reference velocity given so that its h/2 lag
    (``Reference.lagged_velocity``) is xd(t): every feedback term is zero."""
    rng, h = np.random.default_rng(seed), robot.model.opt.timestep
    weight = pt.synergy_w(TRUE_S["model"])
    while count:
        t, q = rng.uniform(0.05, 0.95), rng.uniform(-1.0, 1.0, 4)
        if np.linalg.svd(pt.jacobian(q), compute_uv=False)[-1] < 0.3:
            continue  # well away from singular J, where finite differences are accurate
        count -= 1
        _, xd, xdd = pt.reach(t)
        qd = pt.pinv_w(pt.jacobian(q), weight) @ xd
        ref = Reference(pt.tip(q)[None], (xd + h / 2 * xdd)[None], xdd[None])
        yield t, q, qd, _state(robot, q, qd), ref


def test_eq52_null_space_term_is_the_time_derivative_of_the_pinv_solution(arm):
    """qdd_r of the velocity criterion = d/dt (J_W^PI(q) xd(t)) along q(t) = q + (t - t0) qd."""
    robot = Robot(arm)
    ctl = controllers.make("velocity", robot, weights="model")
    weight, eps, worst, largest_null = pt.synergy_w(TRUE_S["model"]), 1e-4, 0.0, 0.0
    for t, q, qd, state, ref in _states_along_motions(robot, 20, seed=11):
        def qd_r(s: float) -> np.ndarray:
            return pt.pinv_w(pt.jacobian(q + s * qd), weight) @ pt.reach(t + s)[1]

        def central(e: float) -> np.ndarray:
            return (qd_r(e) - qd_r(-e)) / (2 * e)

        fd = (4 * central(eps / 2) - central(eps)) / 3  # Richardson: error O(eps^4)
        jac, jac_dot, xdd = pt.jacobian(q), pt.jacobian_dot(q, qd), pt.reach(t)[2]
        pinv = pt.pinv_w(jac, weight)
        printed = pinv @ (xdd - jac_dot @ qd)  # eq 52's first term, all that survives as printed
        null = fd - printed
        # The null-space term's form: (I - J+ J) W^-1 Jdot^T lambda, lambda = (J W^-1 J^T)^-1 xd.
        lam = np.linalg.solve(jac @ np.linalg.solve(weight, jac.T), pt.reach(t)[1])
        np.testing.assert_allclose(null, (np.eye(4) - pinv @ jac) @ np.linalg.solve(weight, jac_dot.T @ lam),
                                   atol=1e-8)
        res = ctl.resolve(state, ref)
        assert res.damping[0] == 0.0
        worst = max(worst, np.abs(res.qdd_rad_s2[0] - fd).max())
        largest_null = max(largest_null, np.abs(null).max())
    assert worst < 1e-8, f"velocity qdd_r differs from d/dt J_W^PI xd by {worst:.3e} rad/s^2"  # measured 9e-11
    assert largest_null > 0.1, largest_null  # a sign error would show as 2 |null| >> the tolerance


def test_acceleration_resolution_is_the_kkt_minimiser_of_its_criterion(arm):
    """qdd = argmin 1/2 (qdd + k_n qd)^T W (qdd + k_n qd) s.t. J qdd = xdd - Jdot qd, by a KKT solve;
    with k_n > 0 the null-space part of qd decays (the damping sign)."""
    robot = Robot(arm)
    ctl = controllers.make("acceleration", robot, weights="model")
    weight, kn, worst, power = pt.synergy_w(TRUE_S["model"]), ctl.null_damping, 0.0, []
    rng = np.random.default_rng(5)
    for t, q, qd_task, _, ref in _states_along_motions(robot, 20, seed=12):
        jac = pt.jacobian(q)
        null_basis = np.linalg.svd(jac)[2][3]
        qd = qd_task + rng.normal() * null_basis  # add self-motion; the tip velocity is unchanged
        state = _state(robot, q, qd)
        b = pt.reach(t)[2] - pt.jacobian_dot(q, qd) @ qd
        kkt = np.block([[weight, jac.T], [jac, np.zeros((3, 3))]])
        truth = np.linalg.solve(kkt, np.concatenate([-kn * weight @ qd, b]))[:4]
        np.testing.assert_allclose(truth, pt.acceleration_rhs(q, qd, pt.reach(t)[2], weight, kn), atol=1e-10)
        res = ctl.resolve(state, ref)
        worst = max(worst, np.abs(res.qdd_rad_s2[0] - truth).max())
        # The self-motion (the null-space part of qd) is braked: its W-power is negative.
        projector = np.eye(4) - pt.pinv_w(jac, weight) @ jac
        power.append((projector @ qd) @ weight @ (projector @ res.qdd_rad_s2[0]))
    assert worst < 1e-9, f"acceleration qdd differs from the KKT solve by {worst:.3e} rad/s^2"  # measured 3e-12
    assert max(power) < 0, f"the null-space damping accelerates self-motion (power up to {max(power):.3e})"
