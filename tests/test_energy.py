"""The exact energy QP (eqs 64-74) against a general-purpose solver, scipy's SLSQP.

    min_Q 1/2 Q^T W Q + c^T Q + |p^T Q|   s.t.  A Q = b

SLSQP solves the smooth reformulation with a slack s >= |p^T Q|:

    min_{Q, s} 1/2 Q^T W Q + c^T Q + s   s.t.  A Q = b,  s - p^T Q >= 0,  s + p^T Q >= 0

It knows nothing of the two-pieces-plus-kink structure of ``solve_energy_qp``.
Half of the random states are built so that the kink is active (both smooth
pieces invalid); the test counts them. Then the same check runs through
:class:`EnergyController` on real arm states, with the controller's whole
objective (including the acceleration-energy regularisation) written out here
from its definition, not from the controller's internals.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.optimize import minimize

from arm4dof.controllers.reference import Reference
from arm4dof.controllers.energy import EnergyController, solve_energy_qp
from arm4dof.controllers.pseudoinverse import WeightedPinv
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State

N_STATES = 240
REL_TOL = 1e-6
EXACT = WeightedPinv(threshold=1e-12, max_damping=1e-12)  # no damping on these well-posed problems


def slsqp_reference(a: np.ndarray, b: np.ndarray, w: np.ndarray, p: np.ndarray, c: np.ndarray,
                    q0: np.ndarray) -> tuple[np.ndarray, float]:
    """Solve one problem by SLSQP on the slack reformulation; return (Q, cost)."""
    n = w.shape[0]

    def f(z: np.ndarray) -> float:
        q = z[:n]
        return 0.5 * q @ w @ q + c @ q + z[n]

    def grad(z: np.ndarray) -> np.ndarray:
        return np.concatenate([w @ z[:n] + c, [1.0]])

    cons = [
        {"type": "eq", "fun": lambda z: a @ z[:n] - b, "jac": lambda z: np.hstack([a, np.zeros((a.shape[0], 1))])},
        {"type": "ineq", "fun": lambda z: np.array([z[n] - p @ z[:n], z[n] + p @ z[:n]]),
         "jac": lambda z: np.array([np.append(-p, 1.0), np.append(p, 1.0)])},
    ]
    z0 = np.append(q0, abs(p @ q0) + 1.0)
    sol = minimize(f, z0, jac=grad, constraints=cons, method="SLSQP",
                   options={"ftol": 1e-15, "maxiter": 1000})
    q = sol.x[:n]
    return q, energy_cost(q, w, p, c)


def energy_cost(q: np.ndarray, w: np.ndarray, p: np.ndarray, c: np.ndarray) -> float:
    """1/2 Q^T W Q + c^T Q + |p^T Q|."""
    return float(0.5 * q @ w @ q + c @ q + abs(p @ q))


def random_problem(rng: np.random.Generator, kink: bool) -> tuple[np.ndarray, ...]:
    """A random problem; with ``kink`` p is made orthogonal to the c-only solution.

    Then p^T Q+ = -p^T P p < 0 and p^T Q- = +p^T P p > 0 (P the projected W^-1),
    so neither smooth piece is valid and the minimiser lies on the kink.
    """
    n, m = 4, 3
    g = rng.normal(size=(n, n))
    w = g @ g.T + 0.1 * np.eye(n)
    a = rng.normal(size=(m, n))
    b, c = rng.normal(size=m), rng.normal(size=n)
    p = rng.normal(size=n) * 10.0 ** rng.uniform(-1, 1)
    if kink:
        q_c = EXACT.solve(a[None], w, b[None], offset=c[None]).x[0]
        p = p - (p @ q_c) / (q_c @ q_c) * q_c
    return a, b, w, p, c


def test_exact_solver_matches_slsqp_on_random_states():
    rng = np.random.default_rng(2024)
    problems = [random_problem(rng, kink=(i % 2 == 0)) for i in range(N_STATES)]
    a, b, w, p, c = (np.stack(x) for x in zip(*problems))
    q, case, damping = solve_energy_qp(EXACT, a, b, w, p, c)
    assert np.all(damping == 0)
    np.testing.assert_allclose(np.einsum("bmn,bn->bm", a, q), b, atol=1e-9)
    n_kink = int(np.sum(case == 0))
    assert n_kink >= N_STATES // 2, f"only {n_kink} kink cases"
    assert np.sum(case == 1) > 10 and np.sum(case == -1) > 10  # both smooth pieces also exercised
    np.testing.assert_allclose(np.einsum("bn,bn->b", p[case == 0], q[case == 0]), 0.0, atol=1e-9)
    for i in range(N_STATES):
        q_ref, f_ref = slsqp_reference(a[i], b[i], w[i], p[i], c[i], q0=q[i] + 0.1)
        f_exact = energy_cost(q[i], w[i], p[i], c[i])
        scale = max(1.0, abs(f_ref))
        assert f_exact <= f_ref + REL_TOL * scale, (i, case[i], f_exact, f_ref)
        assert abs(f_exact - f_ref) <= REL_TOL * scale, (i, case[i], f_exact, f_ref)
    print(f"{N_STATES} states, {n_kink} with the kink active")


def test_kink_solution_is_not_either_smooth_piece():
    """On a kink state the naive pieces Q+/Q- are strictly worse than the kink solution."""
    rng = np.random.default_rng(9)
    a, b, w, p, c = random_problem(rng, kink=True)
    q, case, _ = solve_energy_qp(EXACT, a[None], b[None], w[None], p[None], c[None])
    assert case[0] == 0
    plus = EXACT.solve(a[None], w, b[None], offset=(c + p)[None]).x[0]
    minus = EXACT.solve(a[None], w, b[None], offset=(c - p)[None]).x[0]
    f = energy_cost(q[0], w, p, c)
    assert f < energy_cost(plus, w, p, c) - 1e-9
    assert f < energy_cost(minus, w, p, c) - 1e-9


def _arm_states(model: mujoco.MjModel, rng: np.random.Generator, count: int) -> list[mujoco.MjData]:
    """Random arm states (q, qd, motor current) with kinematics current."""
    out = []
    for _ in range(count):
        d = mujoco.MjData(model)
        d.qpos[:] = rng.uniform(-2.5, 2.5, model.nq)
        d.qvel[:] = rng.uniform(-2.0, 2.0, model.nv)
        d.act[:] = rng.uniform(-1.0, 1.0, model.na)
        mujoco.mj_forward(model, d)
        out.append(d)
    return out


@pytest.mark.parametrize("regularisation", [0.0, 1.0])
def test_energy_controller_is_optimal_on_real_arm_states(arm, regularisation):
    """The controller's torque minimises its stated objective under eq 67, checked by SLSQP.

    Objective (the class docstring): 1/2 Q^T W Q + |w . qd Q| + kappa/2 |qdd + k_n qd|_M^2
    with qdd = M^-1 (Q - D), M the integrator's mass (M + h D_implicit), D = bias - passive.
    Constraint: J qdd = xdd* - Jdot qd, xdd* = xdd_ref + k_d (xd_ref(t - h/2) - J qd) + k_p (x_ref - x).
    """
    robot = Robot(arm)
    ctl = EnergyController(robot, regularisation=regularisation)
    rng = np.random.default_rng(17)
    h = arm.opt.timestep
    checked = 0
    for d in _arm_states(arm, rng, 40):
        state = State.from_data(robot, d)
        ref = Reference(state.tip_m + rng.normal(scale=1e-3, size=(1, 3)),
                        rng.normal(scale=0.3, size=(1, 3)), rng.normal(scale=1.0, size=(1, 3)))
        res = ctl(state, ref)
        if res.damping[0] > 0:
            continue  # near-singular J: the damped problem is a different one
        checked += 1
        mass = state.mass[0] + h * np.diag(robot.implicit_damping)
        drift = state.bias_nm[0] - state.passive_nm[0]
        jac, qd = state.jac[0], state.qd[0]
        xd_lag = ref.xd_m_s[0] - 0.5 * h * ref.xdd_m_s2[0]
        xdd_cmd = (ref.xdd_m_s2[0] + ctl.kd * (xd_lag - jac @ qd) + ctl.kp * (ref.x_m[0] - state.tip_m[0]))
        rhs = xdd_cmd - state.jac_dot_qd[0]
        minv = np.linalg.inv(mass)
        a = jac @ minv
        b = rhs + a @ drift
        p = ctl.w * qd

        def objective(q: np.ndarray) -> float:
            qdd = minv @ (q - drift)
            e = qdd + ctl.null_damping * qd
            return float(0.5 * q @ ctl.weight @ q + abs(p @ q) + 0.5 * regularisation * e @ mass @ e)

        # Expand the kappa term into W', c (and a constant) for the SLSQP reference.
        w_full = ctl.weight + regularisation * minv
        w_full = 0.5 * (w_full + w_full.T)
        c_full = regularisation * (ctl.null_damping * qd - minv @ drift)
        const = objective(np.zeros(4))
        q_ref, _ = slsqp_reference(a, b, w_full, p, c_full, q0=res.torque_cmd_nm[0] + 1.0)
        q_ctl = res.torque_cmd_nm[0]
        np.testing.assert_allclose(jac @ (minv @ (q_ctl - drift)), rhs, atol=1e-8)  # eq 67 holds
        f_ctl, f_ref = objective(q_ctl), objective(q_ref)
        assert abs(energy_cost(q_ref, w_full, p, c_full) + const - f_ref) <= 1e-8 * max(1.0, abs(f_ref))
        scale = max(1.0, abs(f_ref))
        assert f_ctl <= f_ref + REL_TOL * scale, (f_ctl, f_ref)
        assert abs(f_ctl - f_ref) <= REL_TOL * scale
    assert checked >= 30
