"""The whole-reach problem of ``arm4dof optimal``: the path constraint, cost <= local, a second solver, errors.

Small grids (N = 4 to 20) keep each test to a few seconds.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

pytest.importorskip("casadi")

from arm4dof.assets import load_model  # noqa: E402
from arm4dof.controllers import Robot  # noqa: E402
from arm4dof.envs.core.task import start_angles  # noqa: E402
from arm4dof.envs.core.trajectory import HumanLikeReach  # noqa: E402
from arm4dof.errors import SolverError, UsageError  # noqa: E402
from arm4dof.experiments.optimal.compare import PATH_TOLERANCE_M, compare_criteria, cost_weights, dense_path_error_m  # noqa: E402
from arm4dof.experiments.optimal.costs import GAUSS_FRACTIONS, gauss_points  # noqa: E402
from arm4dof.experiments.optimal.model import SymbolicArm  # noqa: E402
from arm4dof.experiments.optimal.problem import SolverSettings, solve_whole_reach  # noqa: E402


@pytest.fixture(scope="module")
def setup():
    robot = Robot(load_model())
    reach = HumanLikeReach()
    return robot, SymbolicArm(robot), reach, np.array(start_angles(robot, reach.start_m)), cost_weights(robot)


def _solve(setup, criterion, n, **kwargs):
    robot, arm, reach, q0, weights = setup
    return solve_whole_reach(criterion, robot, arm, kwargs.pop("reach", reach), q0, intervals=n, **weights, **kwargs)


def _tip_error_at_knots(robot, opt, reach):
    data, worst = mujoco.MjData(robot.model), 0.0
    for t, q in zip(opt.time_s, opt.q_rad):
        data.qpos[:] = q
        mujoco.mj_kinematics(robot.model, data)
        worst = max(worst, np.linalg.norm(data.site_xpos[robot.site_id] - reach(t)[0]))
    return worst


@pytest.fixture(scope="module")
def compared():
    """One shared comparison (velocity and jerk at N = 8) that several tests read."""
    return compare_criteria(["velocity", "jerk"], intervals=8)


def test_the_optimum_holds_the_path_at_every_knot(setup, compared):
    robot, _, reach, q0, _ = setup
    for c in compared[0]:
        opt = c.optimum
        assert opt.status == "Solve_Succeeded"
        assert _tip_error_at_knots(robot, opt, reach) < 1e-6  # MuJoCo's kinematics, not the symbolic model's
        assert np.abs(opt.q_rad[0] - q0).max() < 1e-12


def test_global_cost_never_exceeds_the_local_runs_under_the_same_integral(compared):
    comparisons, record = compared
    for c in comparisons:
        assert c.global_cost <= c.local_cost, c.criterion
        assert c.global_cost == pytest.approx(c.optimum.objective, rel=1e-9)  # the objective is that integral
        entry = c.entry()
        assert entry["ratio"] <= 1.0
        # like for like: the local cost is the same spline basis on the same knots, fitted to the log
        assert entry["local_cost_estimator"] == "spline_fit" and entry["local_cost"] == entry["local_cost_estimates"]["spline_fit"]
        assert set(entry["local_cost_estimates"]) == {"spline_fit", "difference_1ms", "difference_5ms"}
        assert set(entry["energy_balance"]) >= {"electrical_j", "copper_loss_j", "residual_j"}
    assert record["intervals"] == 8 and record["kappa"] == 0.0
    assert comparisons[1].local.summary["controller"] == "velocity"
    spread = comparisons[0].local_cost_estimates  # the velocity cost does not depend on the estimator
    assert max(spread.values()) / min(spread.values()) < 1.01, spread
    for c in comparisons:  # the playback closes the loop with the local run's own gains (velocity: kv 60, kx 50)
        local = c.local.provenance["controller_options"]
        played = record["playback"]["options"][c.criterion]
        assert played["name"] == "playback" and c.entry()["playback_gains"]["kx"] == local["kx"] == played["kx"] > 0
        assert played["kv"] == local["kv"] and played["kd"] == local["kx"] and played["kq"] == 0.0


def test_playback_tip_feedback_corrects_a_disturbed_start(setup, compared):
    """With the local run's tip gains, the playback of a spline shifted off the path returns to eq 90;
    without them (joint gains alone) it stays off: the tip feedback acts."""
    from arm4dof.controllers.playback import JointSpline, PlaybackController
    from arm4dof.experiments.reach import run_reach

    robot = setup[0]
    opt = compared[0][0].optimum
    shifted = JointSpline(opt.time_s, opt.q_rad + np.array([0.0, 0.02, 0.0, 0.0]), opt.qd_rad_s, opt.qdd_rad_s2)
    errors = {}
    for label, gains in (("joint", {"kq": 400.0, "kv": 40.0}), ("tip", {"kq": 0.0, "kv": 60.0, "kx": 50.0, "kd": 50.0})):
        run = run_reach("optimal_test", controller=PlaybackController(robot, trajectory=shifted, **gains))
        errors[label] = np.linalg.norm(run.trace.tip_error_m[-1])
    assert errors["tip"] < 0.2 * errors["joint"], errors


def test_between_the_knots_the_path_error_is_measured_densely_and_flagged(setup, compared):
    """The 1e-6 m holds at the knots (the constraint); between them it is measured, recorded and flagged."""
    robot, _, reach, _, _ = setup
    for c in compared[0]:
        error = c.entry()["path_error_m"]
        assert error["knots"] < 1e-6 and error["dense"] >= error["knots"]
        mids = c.optimum.time_s[:-1] + 0.37 * np.diff(c.optimum.time_s)  # not one of the dense points
        data = mujoco.MjData(robot.model)
        for t, q in zip(mids, c.optimum.spline()(mids)[0]):
            data.qpos[:] = q
            mujoco.mj_kinematics(robot.model, data)
            assert np.linalg.norm(data.site_xpos[robot.site_id] - reach(t)[0]) <= 1.5 * error["dense"]
        assert error["within_tolerance"] == (error["dense"] <= PATH_TOLERANCE_M)
        assert c.entry()["path_error_max_m"] == max(error["knots"], error["dense"])
    coarse = _solve(setup, "jerk", 2)
    assert dense_path_error_m(robot, coarse, reach) > 10 * PATH_TOLERANCE_M  # N = 2 leaves the path by cm


def test_the_end_rest_rule_stops_the_joints(setup, compared):
    free = next(c for c in compared[0] if c.criterion == "jerk")
    assert free.entry()["qd_final_norm_rad_s"] > 1e-3  # free: the joints still move at T
    rest = _solve(setup, "jerk", 8, end="rest")
    assert np.abs(rest.qd_rad_s[-1]).max() < 1e-9
    assert rest.objective >= free.optimum.objective  # a constraint more costs no less
    with pytest.raises(UsageError, match="end must be"):
        _solve(setup, "jerk", 4, end="stop")
    assert compared[1]["end_rule"].startswith("qd(T), qdd(T) free")


def _inverse_torques(robot, spline, times):
    """MuJoCo's own inverse dynamics (mj_inverse) along ``spline`` at ``times``, ``(P, n)`` [N m]."""
    data, out = mujoco.MjData(robot.model), []
    for q, qd, qdd in zip(*spline(times)):
        data.qpos[:], data.qvel[:], data.qacc[:] = q, qd, qdd
        mujoco.mj_inverse(robot.model, data)
        out.append(data.qfrc_inverse.copy())
    return np.array(out)


def _motor_current_and_voltage(robot, spline, times, step_s=1e-6):
    """Eqs 9-11 in numpy: i = tau / (N K), u = R i + L di/dt + K N qd, di/dt by central differences [A, V]."""
    nk = robot.gear * robot.motorconst
    tau = _inverse_torques(robot, spline, times)
    rate = (_inverse_torques(robot, spline, times + step_s) - _inverse_torques(robot, spline, times - step_s)) / (2 * step_s)
    return tau / nk, (robot.resistance_ohm * tau + robot.inductance_h * rate) / nk + nk * spline(times)[1]


def test_a_binding_current_limit_holds_at_the_quadrature_points(setup):
    """T = 0.75 s: without the limits the jerk optimum draws 5.8 A; with them the 5 A limit binds at the Gauss
    points (checked by eqs 9-11 on MuJoCo's inverse dynamics) and is exceeded by a few % between them."""
    robot, arm, _, _, weights = setup
    fast = HumanLikeReach(duration_s=0.75)
    opt = solve_whole_reach("jerk", robot, arm, fast, np.array(start_angles(robot, fast.start_m)), intervals=8, **weights)
    i_max = robot.force_limit_nm / robot.motorconst
    current, voltage = _motor_current_and_voltage(robot, opt.spline(), gauss_points(8, 0.75)[0])
    assert np.abs(current).max() <= i_max.max() * (1 + 1e-6) and np.abs(current).max() > i_max.max() * (1 - 1e-4)
    assert np.abs(voltage).max() <= robot.ctrlrange_v[:, 1].max() * (1 + 1e-6)
    dense_current, _ = _motor_current_and_voltage(robot, opt.spline(), np.linspace(0, 0.75, 321)[1:-1])
    assert np.abs(dense_current).max() <= 1.1 * i_max.max()  # between the points: within 10 % (6.7 % measured)


def test_eq_64_cost_and_its_slack_against_numpy(setup):
    """The energy cost of an optimum against eq 64 evaluated in numpy on MuJoCo's torques, and the objective
    (with the slacks for |p^T tau|) equal to it: since s >= |p^T tau| at every point, s = |p^T tau|."""
    from arm4dof.experiments.optimal.compare import cost_of, spline_samples

    robot, arm, reach, _, weights = setup
    opt = _solve(setup, "energy", 4)
    times, c = gauss_points(4, 1.0)
    tau = _inverse_torques(robot, opt.spline(), times)
    qd = opt.spline()(times)[1]
    power = np.sum(weights["w"] * qd * tau, axis=1)
    integrand = 0.5 * np.einsum("pi,ij,pj->p", tau, weights["energy_weight"], tau) + np.abs(power)
    numpy_cost = float(np.sum(c * integrand))
    assert cost_of("energy", arm, spline_samples(opt.spline(), times), c, weights) == pytest.approx(numpy_cost, rel=1e-9)
    assert opt.objective == pytest.approx(numpy_cost, rel=1e-7)  # the slacks equal |p^T tau|
    assert np.sum(c * np.abs(power)) > 0.05 * numpy_cost  # the |p| term matters here


def _slsqp_objective(robot, n, dt, weights_s, times):
    """The torque-change cost of the transcription written again: the spline in numpy, torques from MuJoCo's
    own inverse dynamics (mj_inverse), the rate from the quadratic through each interval's three points."""
    model, data, nv = robot.model, mujoco.MjData(robot.model), robot.nv
    f = np.asarray(GAUSS_FRACTIONS)
    lag = np.array([[(2 * f[i] - sum(f[m] for m in range(3) if m != j))
                     / np.prod([f[j] - f[m] for m in range(3) if m != j]) for j in range(3)] for i in range(3)])

    def cost(z):
        q, qd, qdd = z.reshape(3, n + 1, nv)
        total = 0.0
        for k in range(n):
            jerk = (qdd[k + 1] - qdd[k]) / dt
            taus = []
            for s in f * dt:
                data.qpos[:] = q[k] + s * qd[k] + s * s / 2 * qdd[k] + s**3 / 6 * jerk
                data.qvel[:] = qd[k] + s * qdd[k] + s * s / 2 * jerk
                data.qacc[:] = qdd[k] + s * jerk
                mujoco.mj_inverse(model, data)
                taus.append(data.qfrc_inverse.copy())
            rates = lag @ np.array(taus) / dt
            total += 0.5 * np.sum(np.array([5, 8, 5]) / 18 * dt * np.sum(rates**2, axis=1))
        return total
    return cost


def test_a_second_solver_agrees_on_a_small_case(setup):
    """SLSQP (scipy) on the transcription written again with MuJoCo's dynamics, from IPOPT's optimum disturbed."""
    from scipy.optimize import minimize

    robot, _, reach, q0, _ = setup
    n, nv = 4, robot.nv
    dt = 1.0 / n
    opt = _solve(setup, "torque_change", n)
    times, weights_s = gauss_points(n, 1.0)
    cost = _slsqp_objective(robot, n, dt, weights_s, times)
    assert cost(np.concatenate([opt.q_rad, opt.qd_rad_s, opt.qdd_rad_s2]).ravel()) == pytest.approx(opt.objective,
                                                                                                     rel=1e-9)
    data, jac = mujoco.MjData(robot.model), np.zeros((3, nv))
    x_ref, xd_ref, _ = reach(np.linspace(0, 1, n + 1))

    def equalities(z):
        q, qd, qdd = z.reshape(3, n + 1, nv)
        rows = [qd[1:] - qd[:-1] - dt * (qdd[:-1] + qdd[1:]) / 2,
                q[1:] - q[:-1] - dt * qd[:-1] - dt**2 * (2 * qdd[:-1] + qdd[1:]) / 6, q[:1] - q0]
        tips = []
        for k in range(1, n + 1):
            data.qpos[:] = q[k]
            mujoco.mj_kinematics(robot.model, data)
            tips.append(data.site_xpos[robot.site_id] - x_ref[k])
        data.qpos[:] = q0
        mujoco.mj_forward(robot.model, data)
        mujoco.mj_jacSite(robot.model, data, jac, None, robot.site_id)
        return np.concatenate([np.ravel(rows[0]), np.ravel(rows[1]), np.ravel(rows[2]), np.ravel(tips),
                               jac @ qd[0] - xd_ref[0]])

    z_opt = np.concatenate([opt.q_rad, opt.qd_rad_s, opt.qdd_rad_s2]).ravel()
    start = z_opt + 0.01 * np.random.default_rng(0).standard_normal(z_opt.size)
    res = minimize(cost, start, method="SLSQP", constraints=[{"type": "eq", "fun": equalities}],
                   options={"maxiter": 500, "ftol": 1e-12})
    assert res.success, res.message
    assert res.fun == pytest.approx(opt.objective, rel=1e-5)
    assert np.abs(res.x - z_opt).max() < 1e-3
    peak = np.abs(opt.qd_rad_s).max() * 156 * 0.06035  # back-EMF: the voltage limit was far from active
    assert peak < 48


def test_bad_inputs_are_named(setup):
    for bad in (1, 0, -3, True, 2.5, 10**6):
        with pytest.raises(UsageError, match="intervals"):
            _solve(setup, "jerk", bad)
        with pytest.raises(UsageError, match="intervals"):  # before the local runs
            compare_criteria(["jerk"], intervals=bad)
    with pytest.raises(UsageError, match="unknown criterion"):
        _solve(setup, "comfort", 4)
    with pytest.raises(UsageError, match="unknown criteria"):
        compare_criteria(["jerk", "comfort"], intervals=4)


def test_an_infeasible_reach_is_reported_with_ipopts_status(setup):
    far = HumanLikeReach(end_m=(3.0, 3.0, 3.0))  # 3.5 m from the shoulder: refused before any work
    with pytest.raises(UsageError, match="leaves the arm's reach"):
        _solve(setup, "jerk", 2, reach=far)
    fast = HumanLikeReach(duration_s=0.3)  # within reach, but more current than the motors have
    with pytest.raises(SolverError, match="IPOPT did not solve.*status"):
        _solve(setup, "jerk", 4, reach=fast, settings=SolverSettings(max_iter=20))


def test_a_signal_during_the_solve_is_an_interrupt_not_a_failed_solve(setup, monkeypatch):
    """CasADi turns the handler's exception into a failed solve; the caller must still see the signal.

    SIGTERM, sent from IPOPT's first iteration callback: it reaches the handler even where the test
    process started with SIGINT ignored (a background job), and it lands inside IPOPT for certain."""
    import os
    import signal

    from arm4dof.errors import Interrupted
    from arm4dof.experiments.optimal import problem
    from arm4dof.interrupts import interrupts_raised

    transcribe = problem._transcribe
    iterations = []

    def with_signal(*args, **kwargs):
        opti, knots, x_ref = transcribe(*args, **kwargs)
        opti.callback(lambda i: iterations.append(i) or (i == 1 and os.kill(os.getpid(), signal.SIGTERM)))
        return opti, knots, x_ref

    monkeypatch.setattr(problem, "_transcribe", with_signal)
    with pytest.raises(Interrupted) as caught:
        with interrupts_raised():
            _solve(setup, "jerk", 6)
    assert caught.value.signum == signal.SIGTERM and iterations[-1] == 1  # IPOPT stopped at the signal


def test_a_cost_above_the_local_one_on_a_coarse_grid_is_blamed_on_the_local_fit_not_on_ipopt():
    """At N = 2 the velocity optimum costs more than the local run (IPOPT reaches the same optimum from rest
    and from the local path): the local run's spline fit, where its cost is read, is ~1 cm off eq 90 at the
    knots, no feasible point of the problem. The entry records that and the section says so."""
    from arm4dof.experiments import report
    from arm4dof.experiments.optimal.report import optimal_section

    comparisons, record = compare_criteria(["velocity"], intervals=2)
    entry = comparisons[0].entry()
    assert entry["global_cost"] > entry["local_cost"]
    fit = entry["local_fit"]
    assert fit["knots_path_error_m"] > PATH_TOLERANCE_M and fit["start_q_offset_rad"] > 1e-3
    assert not fit["feasible_within_tolerance"]
    data = report.jsonable({"criteria": {"velocity": entry}, "options": record})
    text = " ".join(optimal_section(data))
    assert "IPOPT's optimum is a local one" not in text
    assert f"{fit['knots_path_error_m'] * 1e3:.3g} mm off eq 90 at the knots" in text


def test_a_solve_stopped_at_ipopts_acceptable_level_is_named_not_passed_off_as_the_stated_tolerance():
    """CasADi counts IPOPT's Solved_To_Acceptable_Level as success: the optimum then meets only the acceptable
    tolerances, which optimal.json names and the section and the warning say."""
    from arm4dof.experiments import report
    from arm4dof.experiments.optimal.report import optimal_section, solver_warnings

    settings = SolverSettings(tol=1e-30, constr_viol_tol=1e-30, max_iter=200)  # tol unreachable: acceptable stop
    comparisons, record = compare_criteria(["velocity"], intervals=4, settings=settings)
    entry = comparisons[0].entry()
    assert entry["solver"]["status"] == "Solved_To_Acceptable_Level"
    tol = record["tolerances"]
    assert tol["acceptable_tol"] == 1e-6 and tol["acceptable_constr_viol_tol"] == 1e-2 and tol["acceptable_iter"] == 15
    data = report.jsonable({"criteria": {"velocity": entry}, "options": record})
    text = " ".join(optimal_section(data))
    assert "Solved_To_Acceptable_Level" in text and "acceptable_tol = 1e-06" in text
    assert solver_warnings(data) and "velocity" in solver_warnings(data)[0]


def test_a_signal_inside_ipopt_leaves_no_casadi_warning_beside_the_one_line(setup, monkeypatch, capfd):
    """A signal that CasADi's own check finds inside IPOPT (no Python callback) makes CasADi print a
    KeyboardInterruptException warning; the command's one line about the signal is all there is."""
    import contextlib
    import os
    import signal
    import threading

    from arm4dof.errors import Interrupted
    from arm4dof.experiments.optimal import problem
    from arm4dof.interrupts import interrupts_raised

    noted = problem._signals_noted

    @contextlib.contextmanager
    def then_a_signal():
        with noted() as note:
            threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGTERM)).start()
            yield note

    monkeypatch.setattr(problem, "_signals_noted", then_a_signal)
    with pytest.raises(Interrupted):
        with interrupts_raised():
            _solve(setup, "jerk", 60)
    assert "KeyboardInterruptException" not in capfd.readouterr().err
