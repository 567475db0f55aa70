"""The energy criteria's compiled step (controllers/_energy.pyx): its rare paths and argument checks.

Truth, each written here from the definitions: the damped pseudoinverse solve in dense numpy
(np.linalg.eigvalsh, np.linalg.solve) for the kink's damped 4-row system; scipy's SLSQP for a task
of other than 3 rows; the QP's build (eqs 64, 67, 74) from the state's own arrays.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.controllers import _energy
from arm4dof.controllers.energy import solve_energy_qp
from arm4dof.controllers.limits import limit_cost
from arm4dof.controllers.pseudoinverse import WeightedPinv
from arm4dof.controllers.reference import Reference
from arm4dof.controllers.state import State
from arm4dof.errors import ControllerInputError
from arm4dof.experiments.energy_study import random_states
from test_energy import EXACT, energy_cost, random_problem, slsqp_reference


def damped_solve(a, w, b, c, threshold, max_damping):
    """min 1/2 x^T W x + c^T x s.t. A x = b with the damped inner matrix, dense numpy, one member."""
    winv = np.linalg.inv(w)
    inner = a @ winv @ a.T
    sigma = np.sqrt(max(np.linalg.eigvalsh(inner)[0], 0.0))
    damping = (1 - min(sigma / threshold, 1.0) ** 2) * max_damping**2 if sigma < threshold else 0.0
    lam = np.linalg.solve(inner + damping * np.eye(len(b)), b + a @ winv @ c)
    return winv @ a.T @ lam - winv @ c, damping


def test_the_kink_of_a_near_singular_task_is_the_damped_four_row_solve():
    """A scaled down to sigma < threshold: the kink's [A; p^T] system is damped by the pseudoinverse's rule."""
    rng = np.random.default_rng(8)
    pinv, rows, checked = WeightedPinv(), [], 0
    for i in range(80):
        a, b, w, p, c = random_problem(rng, kink=True)
        rows.append((a * 10.0 ** rng.uniform(-3, -1), b, w, p, c))
    a, b, w, p, c = (np.stack(x) for x in zip(*rows))
    q, case, damping = solve_energy_qp(pinv, a, b, w, p, c)
    for i in np.flatnonzero(case == 0):
        ak, bk = np.vstack([a[i], p[i]]), np.append(b[i], 0.0)
        want, want_damping = damped_solve(ak, w[i], bk, c[i], pinv.threshold, pinv.max_damping)
        if want_damping == 0.0:
            continue
        checked += 1
        assert damping[i] == pytest.approx(want_damping, rel=1e-9)
        np.testing.assert_allclose(q[i], want, rtol=1e-8, atol=1e-10 * np.abs(want).max())
    assert checked >= 10, checked


def _row_space_kinks(rng, count, eps):
    """Kink problems whose 4-row system [A; p^T] nears a singularity as ``eps`` -> 0 while A does not:
    p = A^T y + eps r, y chosen so that p^T Q_c = 0 (Q_c: the solve of the cost c alone), which puts the
    minimiser on the kink (p^T Q+ < 0 < p^T Q-)."""
    rows = []
    for _ in range(count):
        a, b, w, _, c = random_problem(rng, kink=False)
        q_c = EXACT.solve(a[None], w, b[None], offset=c[None]).x[0]
        y, r = rng.normal(size=3), rng.normal(size=4)
        y = y - (y @ b + eps * (r @ q_c)) / (b @ b) * b
        rows.append((a, b, w, a.T @ y + eps * r, c))
    return (np.stack(x) for x in zip(*rows))


@pytest.mark.parametrize("eps, scale", [(1.0, 1.0), (0.1, 1.0), (0.02, 1.0), (0.5, 0.2)])
def test_the_kink_is_the_four_row_solve_damped_by_its_own_rule(eps, scale):
    """Every kink member, whether taken from the 3-row factor or solved as its own system, is the dense 4-row
    solve with the damping of that system's least singular value (none for most at eps = 1, all at 0.02).
    ``scale`` shrinks A, b and p alike: then some 4-row systems are damped though well conditioned (only the
    near-singularity test, not the condition bound, sends them to their own damped solve)."""
    pinv = WeightedPinv()
    a, b, w, p, c = _row_space_kinks(np.random.default_rng(21), 60, eps)
    a, b, p = scale * a, scale * b, scale * p
    q, case, damping = solve_energy_qp(pinv, a, b, w, p, c)
    kinks = np.flatnonzero(case == 0)
    assert len(kinks) >= 45
    damped = 0
    for i in kinks:
        ak, bk = np.vstack([a[i], p[i]]), np.append(b[i], 0.0)
        want, want_damping = damped_solve(ak, w[i], bk, c[i], pinv.threshold, pinv.max_damping)
        damped += want_damping > 0
        assert damping[i] == pytest.approx(want_damping, rel=1e-9, abs=1e-15)
        np.testing.assert_allclose(q[i], want, rtol=1e-9, atol=1e-11 * np.abs(want).max())
    if scale == 1.0:
        assert {1.0: damped < 20, 0.1: 0 < damped < len(kinks), 0.02: damped == len(kinks)}[eps], damped
    else:
        assert 0 < damped < len(kinks), damped


def test_a_task_of_two_rows_goes_through_the_general_factor_and_is_optimal():
    """m = 2 (and its kink, m = 3 through the Cholesky factor): the optimum SLSQP finds."""
    rng = np.random.default_rng(12)
    rows = [tuple(x[:2] if k in (0, 1) else x for k, x in enumerate(random_problem(rng, kink=False)))
            for _ in range(30)]
    a, b, w, p, c = (np.stack(x) for x in zip(*rows))
    q, case, damping = solve_energy_qp(EXACT, a, b, w, p, c)
    assert np.all(damping == 0) and set(case.tolist()) >= {1, -1}
    np.testing.assert_allclose(np.einsum("bmn,bn->bm", a, q), b, atol=1e-9)
    for i in range(len(b)):
        _, best = slsqp_reference(a[i], b[i], w[i], p[i], c[i], q0=q[i] + 0.1)
        assert energy_cost(q[i], w[i], p[i], c[i]) <= best + 1e-6 * max(1.0, abs(best))


def test_w_that_is_not_positive_definite_is_refused_shared_or_per_member():
    rng = np.random.default_rng(1)
    a, b, w, p, c = (np.stack(x) for x in zip(*[random_problem(rng, kink=False) for _ in range(3)]))
    bad = w.copy()
    bad[1] = -np.eye(4)
    with pytest.raises(ControllerInputError, match="W must be positive definite .*member 1"):
        solve_energy_qp(EXACT, a, b, bad, p, c)
    with pytest.raises(ControllerInputError, match="W must be positive definite"):
        solve_energy_qp(EXACT, a, b, np.diag([1.0, 1.0, 0.0, 1.0]), p, c)


def test_a_member_gets_the_same_numbers_alone_and_in_a_batch(arm):
    robot = controllers.Robot(arm)
    state, ref = random_states(40, seed=4, model=arm)
    for name in ("energy", "energy_regularised"):
        ctrl = controllers.make(name, robot)
        whole = ctrl(state, ref)
        single = ctrl(state.replace(**{f: getattr(state, f)[7:8] for f in state.FIELDS}),
                      Reference(ref.x_m[7:8], ref.xd_m_s[7:8], ref.xdd_m_s2[7:8]))
        assert np.array_equal(single.torque_cmd_nm[0], whole.torque_cmd_nm[7])
        assert np.array_equal(single.qdd_ref_rad_s2[0], whole.qdd_ref_rad_s2[7])
        again = ctrl(state, ref)  # the batch's own layout again, after another one's (the kernel caches one)
        assert np.array_equal(again.torque_cmd_nm, whole.torque_cmd_nm)


def test_the_qp_build_is_eqs_64_67_and_74_with_the_barrier_cost_on_a_limited_arm():
    """``problem()`` against the definitions on arm7 (limited joints): A = J M'^-1, b = xdd* - Jdot qd +
    A D, W' = W + kappa M'^-1, p = w qd, c = kappa (k_n qd - M'^-1 D) + g diag(W' M') dP/dq."""
    from arm4dof.experiments.limits_study import limited_arm7

    model = limited_arm7()
    robot = controllers.Robot(model)
    state, ref = random_states(6, seed=2, model=model)
    ctrl = controllers.make("energy_regularised", robot, limit_gain=30.0)
    assert robot.limits.any
    qp = ctrl.problem(state, ref)
    h = model.opt.timestep
    mass = state.mass + h * np.diag(robot.implicit_damping)
    minv = np.linalg.inv(mass)
    drift = state.bias_nm - state.passive_nm
    xd_lag = ref.xd_m_s - 0.5 * h * ref.xdd_m_s2
    xdd = ref.xdd_m_s2 + ctrl.kd * (xd_lag - state.tip_velocity_m_s) + ctrl.kp * (ref.x_m - state.tip_m)
    a = state.jac @ minv
    kappa = ctrl.kappa
    barrier = limit_cost(robot.limits, state.q, ctrl.limit_gain, ctrl.limit_margin,
                         ctrl.weight @ mass + kappa * np.eye(model.nv))
    np.testing.assert_allclose(qp.a, a, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(qp.b, xdd - state.jac_dot_qd + np.einsum("bij,bj->bi", a, drift), rtol=1e-10)
    np.testing.assert_allclose(qp.weight, ctrl.weight + kappa * minv, rtol=1e-10)
    np.testing.assert_allclose(qp.p, ctrl.w * state.qd)
    c = kappa * (ctrl.null_damping * state.qd - np.einsum("bij,bj->bi", minv, drift)) + barrier
    assert np.abs(barrier).max() > 0  # random q reaches into the barrier's margin
    np.testing.assert_allclose(qp.c, c, rtol=1e-10, atol=1e-12)
    res = ctrl.resolve(state, ref)  # eq 74 on the same build
    np.testing.assert_allclose(res.qdd_rad_s2, np.einsum("bij,bj->bi", minv, res.torque_nm - drift), rtol=1e-9,
                               atol=1e-9)


def test_the_sgn_solver_runs_on_the_same_build_and_agrees_off_the_kink(arm):
    robot = controllers.Robot(arm)
    state, ref = random_states(30, seed=6, model=arm)
    exact = controllers.make("energy", robot)(state, ref)
    sgn_ctrl = controllers.make("energy", robot, solver="sgn")
    sgn = sgn_ctrl(state, ref)
    qp = sgn_ctrl.problem(state, ref)
    off = solve_energy_qp(sgn_ctrl.pinv, qp.a, qp.b, qp.weight, qp.p, qp.c)[1] != 0
    assert sgn_ctrl.sgn_steps == 30 and sgn_ctrl.sgn_cycles <= np.sum(~off) < 5  # it cycles at the kink only
    np.testing.assert_allclose(sgn.torque_cmd_nm[off], exact.torque_cmd_nm[off], rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(sgn.criterion[off], exact.criterion[off], rtol=1e-9)


def test_a_non_finite_state_propagates_nan_without_raising(arm):
    robot = controllers.Robot(arm)
    state, ref = random_states(3, seed=3, model=arm)
    mass = state.mass.copy()
    mass[1, 2, 2] = np.nan
    res = controllers.make("energy_regularised", robot).resolve(state.replace(mass=mass), ref)
    assert np.isnan(res.torque_nm[1]).all() and np.isfinite(res.torque_nm[[0, 2]]).all()


def _step_args(arm, batch=2):
    robot = controllers.Robot(arm)
    state, ref = random_states(batch, seed=5, model=arm)
    ctrl = controllers.make("energy", robot)
    return list(ctrl._step_args(state, ref)) + [0.04, 0.04]


@pytest.mark.parametrize("index, value, error, message", [
    (0, np.zeros(10), ValueError, "buffer has 10 floats"),
    (2, 3, ValueError, "x_ref \\(as batch\\) must have 3 entries along axis 0"),
    (3, np.zeros(3), ValueError, "weight \\(as h_damping\\) must have 3 entries"),
    (3, np.zeros(0), ValueError, "h_damping must have one entry per joint"),
    (4, np.zeros((2, 3), dtype=np.float32), TypeError, "x_ref \\(as batch\\) must be a float64 array"),
    (5, np.zeros((3, 2)).T, TypeError, "xd_ref \\(as batch\\) must be .* with adjacent entries in each row"),
    (6, np.zeros((1, 3)), ValueError, "xdd_ref \\(as batch\\) must have 2 entries"),
    (11, np.ones(3), ValueError, "w \\(as h_damping\\) must have 4 entries"),
    (14, np.zeros((2, 3)), ValueError, "limit must have 4 entries along axis 1"),
    (14, np.zeros((3, 4)), ValueError, "limit must have 2 entries along axis 0"),
    (1, None, ValueError, "state offsets must be >= 0"),
    (14, np.zeros((2, 4)).T, TypeError, "limit must be a C-contiguous"),
])
def test_the_step_kernel_names_a_bad_argument(arm, index, value, error, message):
    args = _step_args(arm)
    args[index] = args[1]._replace(q=-1) if value is None else value  # None: offsets that are not a state's
    for kernel, used in ((_energy.step, args), (_energy.problem, args[:-2])):
        with pytest.raises(error, match=message):
            kernel(*used)


def test_the_qp_kernel_names_a_bad_argument():
    a, b, w, p, c = np.zeros((2, 3, 4)), np.zeros((2, 3)), np.eye(4), np.zeros((2, 4)), np.zeros((2, 4))
    with pytest.raises(ValueError, match="rhs \\(as a\\) must have 3 entries along axis 1"):
        _energy.solve_qp(a, np.zeros((2, 2)), w, p, c, 0.04, 0.04)
    with pytest.raises(ValueError, match="weight \\(as a\\) must have 2 entries along axis 0"):
        _energy.solve_qp(a, b, np.stack([w] * 3), p, c, 0.04, 0.04)
    with pytest.raises(ValueError, match="c \\(as a\\) must have 4 entries"):
        _energy.solve_qp(a, b, w, p, np.zeros((2, 5)), 0.04, 0.04)
    with pytest.raises(TypeError, match="weight must be a numpy array"):
        _energy.solve_qp(a, b, [[1.0]], p, c, 0.04, 0.04)
    with pytest.raises(ValueError, match="at least one row and one column"):
        _energy.solve_qp(np.zeros((2, 0, 4)), np.zeros((2, 0)), w, p, c, 0.04, 0.04)
    with pytest.raises(ValueError, match="p \\(as q\\) must have 2 entries"):
        _energy.eq64_cost(np.zeros((2, 4)), w, np.zeros((3, 4)))
