"""The paper's sgn fixed point (eqs 70-72) against the exact solver, and the two energy names.

Truth: scipy's SLSQP on the smooth slack form (``tests/test_energy.py``) for the optimum, and,
for the iteration, the definition of a fixed point written here: sigma = sgn(p^T Q(sigma)),
with Q(sigma) the minimiser of 1/2 Q^T W Q + (c + sigma p)^T Q subject to A Q = b.
"""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.controllers.energy import eq64_cost, solve_energy_qp, solve_energy_sgn
from arm4dof.controllers.robot import Robot
from arm4dof.experiments.energy_study import Eq64Probe, random_states
from test_energy import EXACT, energy_cost, random_problem, slsqp_reference

N = 60


def _batch(problems):
    return [np.stack(parts) for parts in zip(*problems)]


def test_the_sgn_iteration_finds_the_optimum_off_the_kink_and_cycles_at_it():
    rng = np.random.default_rng(3)
    problems = [random_problem(rng, kink=bool(i % 2)) for i in range(N)]
    a, b, w, p, c = _batch(problems)
    exact, case, _ = solve_energy_qp(EXACT, a, b, w, p, c)
    sgn, iterations, cycled, _ = solve_energy_sgn(EXACT, a, b, w, p, c)
    kink = case == 0
    assert kink.sum() >= N // 2 and not (cycled & ~kink).any()  # it cycles only at the kink, and there
    lucky = kink & ~cycled  # unless p^T Q(0) is exactly 0 (a constructed kink): then Q(0) is the optimum
    assert lucky.sum() <= 3 and np.all(iterations[lucky] == 0)
    # the same minimiser by two factorisations (sgn: the numpy pseudoinverse's triangular solves with W; the
    # exact solver: the compiled member solve with W^-1), equal to the rounding of these W and A (cond(W) <~ 150)
    np.testing.assert_allclose(sgn[~cycled], exact[~cycled], rtol=1e-10, atol=1e-12)
    assert set(iterations[~kink].tolist()) <= {1, 2} and np.all(iterations[cycled] == 2)
    for i in np.flatnonzero(cycled):  # at the kink: a smooth piece, costlier than the true optimum
        _, best = slsqp_reference(a[i], b[i], w[i], p[i], c[i], exact[i])
        got = energy_cost(sgn[i], w[i], p[i], c[i])
        slack = 1e-6 * (1 + abs(best))  # costs can be negative (the c^T Q term)
        assert got > best + slack and energy_cost(exact[i], w[i], p[i], c[i]) <= best + slack
        sigma = np.sign(p[i] @ sgn[i])  # sgn's answer is Q(sigma) for the sigma it did not reproduce
        q_sigma = EXACT.solve(a[i][None], w[i], b[i][None], offset=(c[i] - sigma * p[i])[None]).x[0]
        np.testing.assert_allclose(sgn[i], q_sigma, rtol=1e-10, atol=1e-12)


def test_a_fixed_point_reproduces_its_own_sign():
    rng = np.random.default_rng(5)
    a, b, w, p, c = _batch([random_problem(rng, kink=False) for _ in range(N)])
    _, case, _ = solve_energy_qp(EXACT, a, b, w, p, c)
    a, b, w, p, c = (v[case != 0] for v in (a, b, w, p, c))  # a random problem may sit at the kink too
    sgn, _, cycled, _ = solve_energy_sgn(EXACT, a, b, w, p, c)
    assert len(b) > N // 3 and not cycled.any()
    sigma = np.sign(np.einsum("bn,bn->b", p, sgn))
    q_sigma = EXACT.solve(a, w, b, offset=c + sigma[:, None] * p).x
    np.testing.assert_allclose(sgn, q_sigma, rtol=1e-12, atol=1e-12)


def test_the_two_energy_names_are_eq64_as_printed_and_its_regularised_variant(arm):
    robot = Robot(arm)
    plain, reg = controllers.make("energy", robot), controllers.make("energy_regularised", robot)
    assert plain.options()["regularisation"] == 0.0 and plain.options()["solver"] == "exact"
    assert reg.options()["regularisation"] == 1.0 and reg.options()["null_damping"] == 10.0
    for ctrl in (plain, reg):  # options() rebuilds the same controller under its own name
        again = controllers.make(ctrl.name, robot, **{k: v for k, v in ctrl.options().items() if k != "name"})
        assert again.options() == ctrl.options()
    with pytest.raises(controllers.ControllerInputError, match="solver"):
        controllers.make("energy", robot, solver="newton")


def test_random_states_of_the_arm_agree_with_the_exact_solver(arm):
    robot = Robot(arm)
    state, ref = random_states(200, seed=1, model=arm)
    ctrl = controllers.make("energy", robot)
    qp = ctrl.problem(state, ref)
    exact, case, _ = solve_energy_qp(ctrl.pinv, qp.a, qp.b, qp.weight, qp.p, qp.c)
    sgn, _, cycled, _ = solve_energy_sgn(ctrl.pinv, qp.a, qp.b, qp.weight, qp.p, qp.c)
    assert not (cycled & (case != 0)).any()
    np.testing.assert_allclose(sgn[~cycled], exact[~cycled], rtol=1e-10, atol=1e-10)
    assert np.all(eq64_cost(sgn, ctrl.weight, qp.p) >= eq64_cost(exact, ctrl.weight, qp.p) * (1 - 1e-12))


def test_the_probe_finds_the_regularised_torque_above_the_eq64_optimum_and_eq64_on_it(arm):
    from arm4dof.assets import load_model
    from arm4dof.envs.core import DataStepper, ReachTask, Rollout

    excess = {}
    for name in ("energy", "energy_regularised"):
        robot = Robot(arm)
        ctrl = controllers.make(name, robot)
        probe = Eq64Probe(robot, ctrl)
        Rollout(DataStepper(arm, robot), ReachTask(timestep_s=arm.opt.timestep, duration_s=0.2), ctrl,
                sinks=[probe]).run()
        excess[name] = probe.excess()
    assert abs(excess["energy"]["max"]) < 1e-9  # the run is the optimum it is compared with
    assert excess["energy_regularised"]["median"] > 0.05  # kappa's term costs eq 64 something


def test_the_probe_solved_as_one_batch_is_the_probe_solved_state_by_state():
    """Eq64Probe keeps a run's states and solves them together; each must get its own problem's answer."""
    from arm4dof.assets import load_model
    from arm4dof.envs.core import DataStepper, ReachTask, Rollout
    from arm4dof.experiments.energy_study import Eq64Probe, SgnTally, _solve_both

    model = load_model()
    robot = controllers.Robot(model)
    ctrl = controllers.make("energy_regularised", robot)
    probe, seen = Eq64Probe(robot, ctrl), []

    class Keep:  # the states as the probe saw them, one by one
        def __call__(self, record):
            seen.append(_solve_both(probe.ctrl, record.state, record.ref, SgnTally())[0][0])

    Rollout(DataStepper(model, robot), ReachTask(timestep_s=model.opt.timestep, duration_s=0.05), ctrl,
            sinks=[probe, Keep()]).run()
    assert len(probe.tally.iterations) == len(seen) == 51
    np.testing.assert_allclose(probe.optimum, seen, rtol=1e-12)
    assert probe.excess()["steps"] == 51
