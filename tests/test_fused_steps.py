"""The fused control steps of the pseudoinverse criteria against numpy's own solution, with a full W.

Each criterion's step is one compiled call; here its outputs are recomputed from the state with numpy
(dense inverses, no shared code): the weighted solution with its cost, the criterion value of the
returned field, and the geometric criterion's joint reference step. W is a full SPD matrix, so that
W and W^-1 cannot be confused.
"""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.pseudoinverse import WeightedPinv
from arm4dof.controllers.reference import Reference
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State
from arm4dof.envs.core import BatchStepper


@pytest.fixture(scope="module")
def robot():
    return Robot(load_model())


def live_state(robot: Robot, b: int, seed: int = 0):
    """A state of ``b`` arms at random q, qd and a random reference."""
    rng = np.random.default_rng(seed)
    stepper = BatchStepper(robot.model, b, nthread=1, robot=robot)
    stepper.set_state(np.arange(b), rng.uniform(-0.8, 0.8, (b, robot.nv)), rng.normal(0.0, 0.5, (b, robot.nv)))
    return stepper.state(), Reference(*(rng.normal(0.0, s, (b, 3)) for s in (0.3, 0.5, 2.0)))


def full_weight(n: int) -> np.ndarray:
    a = np.random.default_rng(7).normal(size=(n, n))
    return a @ a.T + n * np.eye(n)


def weighted_solution(jac, w, b, c):
    """argmin 1/2 x^T W x + c^T x s.t. J x = b, undamped (well-conditioned J), from dense inverses."""
    winv = np.linalg.inv(w)
    inner = np.einsum("bmi,ij,bnj->bmn", jac, winv, jac)
    lam = np.linalg.solve(inner, (b + np.einsum("bmi,ij,bj->bm", jac, winv, c))[..., None])[..., 0]
    return np.einsum("ij,bmj,bm->bi", winv, jac, lam) - c @ winv.T


def test_acceleration_step_and_criterion_are_numpys_with_a_full_weight(robot):
    state, ref = live_state(robot, 6)
    w = full_weight(robot.nv)
    ctl = controllers.make("acceleration", robot, weights=w)
    res = ctl.resolve(state, ref)
    lagged = ref.xd_m_s - 0.5 * robot.model.opt.timestep * ref.xdd_m_s2
    xdd = ref.xdd_m_s2 + ctl.kd * (lagged - state.tip_velocity_m_s) + ctl.kp * (ref.x_m - state.tip_m)
    want = weighted_solution(state.jac, w, xdd - state.jac_dot_qd, ctl.null_damping * state.qd @ w.T)
    assert np.all(res.damping == 0)
    np.testing.assert_allclose(res.qdd_rad_s2, want, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(res.criterion, 0.5 * np.einsum("bi,ij,bj->b", want, w, want), rtol=1e-10)


def test_velocity_criterion_is_that_of_the_resolved_joint_velocity(robot):
    state, ref = live_state(robot, 12, seed=1)
    w = full_weight(robot.nv)
    ctl = controllers.make("velocity", robot, weights=w)
    res = ctl.resolve(state, ref)
    lagged = ref.xd_m_s - 0.5 * robot.model.opt.timestep * ref.xdd_m_s2
    want = weighted_solution(state.jac, w, lagged + ctl.kx * (ref.x_m - state.tip_m), np.zeros_like(state.qd))
    far = res.damping == 0  # the undamped members: numpy's exact solution applies there
    assert far.sum() >= 6
    np.testing.assert_allclose(res.qd_rad_s[far], want[far], rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(res.criterion, 0.5 * np.einsum("bi,ij,bj->b", res.qd_rad_s, w, res.qd_rad_s),
                               rtol=1e-12)


def test_geometric_step_is_the_weighted_displacement_and_keeps_its_own_copy_of_q(robot):
    """Two steps at one state: the first's Delta q is W's of eq 35 for Delta x = x_ref(t + h) - x, its criterion
    1/2 Delta q^T W Delta q; the second returns q_r = q + Delta q and qd_r = Delta q / h. An edit of the caller's
    q array after the first step changes neither the returned q_r nor the next step."""
    live, ref = live_state(robot, 3, seed=2)
    arrays = {name: np.array(getattr(live, name)) for name in State.FIELDS}
    w, h = full_weight(robot.nv), robot.model.opt.timestep
    ctl = controllers.make("geometric", robot, weight=w)
    first = ctl.resolve(State(**arrays), ref)
    np.testing.assert_array_equal(first.q_rad, live.q)
    arrays["q"] += 0.01  # the caller reuses its array
    np.testing.assert_array_equal(first.q_rad, live.q)
    second = ctl.resolve(live, ref)
    x_next = ref.x_m + h * ref.xd_m_s + 0.5 * h * h * ref.xdd_m_s2
    dq = weighted_solution(live.jac, w, x_next - live.tip_m, np.zeros_like(live.q))
    assert np.all(first.damping == 0)
    np.testing.assert_allclose(first.criterion, 0.5 * np.einsum("bi,ij,bj->b", dq, w, dq), rtol=1e-9)
    np.testing.assert_allclose(second.q_rad, live.q + dq, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(second.qd_rad_s, dq / h, rtol=1e-7, atol=1e-9)


def test_geometric_takes_an_empty_batch(robot):
    state, ref = live_state(robot, 2)
    empty = State(**{name: np.asarray(getattr(state, name))[:0] for name in State.FIELDS})
    res = controllers.make("geometric", robot).resolve(empty, Reference(*(np.zeros((0, 3)),) * 3))
    assert res.qd_rad_s.shape == (0, robot.nv) and res.criterion.shape == (0,)


def test_a_rank_one_jacobian_gets_the_full_damping():
    """A rank-1 J has sigma = 0: lambda^2 = max_damping^2 for every member, whatever its computed inverse's
    trace (rounding noise of a singular 3x3) says."""
    rng = np.random.default_rng(5)
    u, v = rng.normal(size=(200, 3)), rng.normal(size=(200, 4))
    jac = np.einsum("bi,bj->bij", u, v)
    res = WeightedPinv(threshold=0.04, max_damping=0.04).solve(jac, np.eye(4), rng.normal(size=(200, 3)))
    np.testing.assert_allclose(res.damping, 0.04**2, rtol=1e-9)
