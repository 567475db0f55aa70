"""The extended-Jacobian step's compiled kernel (controllers/_extended_jacobian.pyx) against independent truth.

Truth here is numpy's LAPACK (det, solve) for the LU of J_EXT, the analytic second derivative of a curved
synergy for the callable feed, eq 18's rows for what the step solves, and the damped least-squares formula
for a singular member; and the kernel's argument checks name what is wrong.
"""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.controllers import _extended_jacobian as kernel
from arm4dof.controllers.base import Reference
from arm4dof.controllers.errors import SingularJacobianError
from arm4dof.controllers.synergy_constraint import LinearSynergy, finger_coupling
from arm4dof.controllers.robot import Robot
from arm4dof.envs.core import BatchStepper


def batch(model, q: np.ndarray, qd: np.ndarray):
    """The state of a batch at ``q``, ``qd`` ``(B, n)``."""
    stepper = BatchStepper(model, len(q), nthread=1, robot=Robot(model))
    stepper.set_state(np.arange(len(q)), q, qd)
    return stepper.state()


def random_batch(model, b: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    q, qd = rng.uniform(-0.8, 0.8, (b, model.nv)), rng.normal(0.0, 0.5, (b, model.nv))
    ref = Reference(*(rng.normal(0.0, s, (b, 3)) for s in (0.3, 0.5, 2.0)))
    return batch(model, q, qd), ref


def curved(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """f = q4 - 0.6 sin q3 - 0.1 q2^2, a synergy with a curvature: (d/dt df/dq) v = 0.6 sin(q3) qd3 v3 - 0.2 qd2 v2."""
    f = (q[:, 3] - 0.6 * np.sin(q[:, 2]) - 0.1 * q[:, 1] ** 2)[:, None]
    jf = np.zeros((len(q), 1, q.shape[1]))
    jf[:, 0, 3], jf[:, 0, 2], jf[:, 0, 1] = 1.0, -0.6 * np.cos(q[:, 2]), -0.2 * q[:, 1]
    return f, jf


def test_lu_solve_and_determinant_match_lapack(arm):
    state, _ = random_batch(arm, 9)
    a = np.random.default_rng(1).normal(size=(1, 1, 4))
    at = state.layout.offsets(9)
    j_ext = kernel.extended(state.buffer, at, a, 9)
    np.testing.assert_array_equal(j_ext, np.concatenate([state.jac, np.broadcast_to(a, (9, 1, 4))], axis=1))
    rhs = np.random.default_rng(2).normal(size=(9, 4))
    x, near, det = kernel.solve(state.buffer, at, a, np.zeros(0), rhs, 0.0)
    np.testing.assert_allclose(det, np.linalg.det(j_ext), rtol=1e-12)
    np.testing.assert_allclose(x, np.linalg.solve(j_ext, rhs[..., None])[..., 0], rtol=1e-10, atol=1e-12)
    assert not near.any()


def test_the_step_solves_eq_18_rows_with_the_curvature_of_a_callable_synergy(arm):
    """qd_r and qdd_r of the callable feed satisfy J_EXT qd_r = [xd*; -k_f f] and
    J_EXT qdd_r = [xdd* - Jdot qd_r; -k_f (df/dq) qd - (d/dt df/dq) qd_r], the last term analytic, d/dt df/dq
    taken along the arm's motion qd (as Jdot is for the task rows)."""
    state, ref = random_batch(arm, 5)
    ctl = controllers.make("extended_jacobian", Robot(arm), constraint=curved)
    res = ctl.resolve(state, ref)
    f, jf = curved(state.q)
    j_ext = np.concatenate([state.jac, jf], axis=1)
    h, q, v = arm.opt.timestep, state.q, res.qd_rad_s
    lagged = ref.xd_m_s - 0.5 * h * ref.xdd_m_s2
    np.testing.assert_allclose(np.einsum("bij,bj->bi", j_ext, v)[:, :3], lagged + ctl.kx * (ref.x_m - state.tip_m),
                               rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(np.einsum("bij,bj->bi", j_ext, v)[:, 3], -ctl.kf * f[:, 0], rtol=1e-10, atol=1e-10)
    acc = np.einsum("bij,bj->bi", j_ext, res.qdd_rad_s2)
    xdd = ref.xdd_m_s2 + ctl.kx * (lagged - state.tip_velocity_m_s)
    np.testing.assert_allclose(acc[:, :3], xdd - np.einsum("bij,bj->bi", state.jac_dot, v), rtol=1e-9, atol=1e-9)
    qd = state.qd
    bend = 0.6 * np.sin(q[:, 2]) * qd[:, 2] * v[:, 2] - 0.2 * qd[:, 1] * v[:, 1]
    assert np.abs(bend).max() > 1e-2  # the term matters here
    np.testing.assert_allclose(acc[:, 3], -ctl.kf * np.einsum("bn,bn->b", jf[:, 0], state.qd) - bend,
                               rtol=1e-6, atol=1e-6)  # central difference, eps = 1e-6
    np.testing.assert_allclose(res.criterion, 0.5 * f[:, 0] ** 2, rtol=1e-15)


def test_a_linear_synergy_gives_what_the_same_callable_gives(arm):
    """The two feeds (A and b; f, df/dq and a central difference) are one kernel: the same numbers."""
    state, ref = random_batch(arm, 4, seed=3)
    synergy = LinearSynergy(matrix=np.array([[0.1, -0.3, -0.7, 1.0]]), offset=np.array([0.05]))
    robot = Robot(arm)
    as_callable = lambda q: (q @ synergy.matrix.T - synergy.offset, np.broadcast_to(synergy.matrix, (len(q), 1, 4)))
    a = controllers.make("extended_jacobian", robot, constraint=synergy).resolve(state, ref)
    b = controllers.make("extended_jacobian", robot, constraint=as_callable).resolve(state, ref)
    for field in ("qd_rad_s", "qdd_rad_s2", "criterion"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=1e-13, atol=1e-14)


def test_a_damped_member_solves_the_damped_least_squares_rows(arm):
    """on_singular="damp": member 0 (ratio 1 at q = 0, det J_EXT = 0) gets qd_r = J^T (J J^T + lambda^2 I)^-1 r."""
    coupling = finger_coupling(4, leader=2, follower=3, ratio=1.0)
    state = batch(arm, np.array([[0.0] * 4, [0.1, -0.2, 0.3, 0.3]]), np.zeros((2, 4)))
    ref = Reference(*(np.random.default_rng(4).normal(0.0, s, (2, 3)) for s in (0.3, 0.5, 2.0)))
    ctl = controllers.make("extended_jacobian", Robot(arm), constraint=coupling, on_singular="damp")
    res = ctl.resolve(state, ref)
    j = np.concatenate([state.jac[0], coupling.matrix])
    lam2 = ctl._damping(j[None])[0]
    rows = np.concatenate([ref.xd_m_s[0] - 0.5 * arm.opt.timestep * ref.xdd_m_s2[0]
                           + ctl.kx * (ref.x_m[0] - state.tip_m[0]), [0.0]])
    np.testing.assert_allclose(res.qd_rad_s[0], j.T @ np.linalg.solve(j @ j.T + lam2 * np.eye(4), rows), rtol=1e-12)
    assert res.damping[0] == lam2 and res.damping[1] == 0.0


def test_a_raise_leaves_the_barrier_shift_alone():
    """A singular J_EXT raises before the kernel writes the shift s (a later step starts it at f)."""
    from arm4dof.experiments.limits_study import limited_arm7

    model = limited_arm7()
    a = np.zeros((4, 7))
    a[0, 2] = a[1, 4] = a[2, 6] = a[3, 4] = 1.0  # row 3 repeats row 1: J_EXT is singular everywhere
    ctl = controllers.make("extended_jacobian", Robot(model), constraint=LinearSynergy(a, np.zeros(4)))
    state, ref = random_batch(model, 2)
    with pytest.raises(SingularJacobianError, match=r"det J_EXT = -?0 \(\|det\| < 1e-06\)"):
        ctl.resolve(state, ref)
    assert ctl._shift is None


@pytest.mark.parametrize("change, error, message", [
    ({"x_ref": np.zeros((3, 2)).T}, TypeError, "x_ref must be a float64 array of 2 dimensions with adjacent entries"),
    ({"xdd_ref": np.zeros((3, 3))}, ValueError, "xdd_ref must have 2 entries along axis 0"),
    ({"synergy": np.zeros((1, 2, 4))}, ValueError, r"synergy must be \(1 or B, n - 3, n\)"),
    ({"synergy": np.zeros((3, 1, 4))}, ValueError, r"synergy \(1 or B members\) must have 2 entries"),
    ({"f": np.zeros((2, 2))}, ValueError, "f must have 1 entries along axis 1"),
    ({"offset": np.zeros(3)}, ValueError, "offset must have 1 entries"),
    ({"damping": np.zeros(5)}, ValueError, "damping must have 2 entries"),
    ({"cost": np.zeros((2, 3))}, ValueError, "cost must have 4 entries along axis 1"),
    ({"cost": np.zeros((2, 4)), "shift": np.zeros((2, 1), dtype=np.float32)}, TypeError, "shift must be"),
    ({"buffer": np.zeros(10)}, ValueError, "buffer has 10 floats"),
    ({"at": lambda at: at._replace(q=-8)}, ValueError, "state offsets must be >= 0"),
    ({"curvature": lambda qd: np.zeros((2, 2))}, ValueError, r"curvature\(qd_r\) must have 1 entries"),
])
def test_kernel_arguments_are_checked_and_named(arm, change, error, message):
    state, ref = random_batch(arm, 2)
    args = {"buffer": state.buffer, "at": state.layout.offsets(2), "x_ref": ref.x_m, "xd_ref": ref.xd_m_s,
            "xdd_ref": ref.xdd_m_s2, "synergy": np.array([[[0.0, 0.0, -2 / 3, 1.0]]]), "f": np.zeros((0, 1)),
            "offset": np.zeros(1), "curvature": None, "damping": np.zeros(0), "cost": np.zeros((0, 0)),
            "shift": np.zeros((0, 0)), "fresh": False, "h": 1e-3, "kx": 50.0, "kf": 50.0, "det_tol": 1e-6}
    kernel.resolve(**args)  # the unchanged arguments are fine
    if "at" in change:  # offsets made from the good ones
        change = {"at": change["at"](args["at"])}
    with pytest.raises(error, match=message):
        kernel.resolve(**{**args, **change})


def test_an_exactly_singular_j_ext_raises_even_with_det_tol_zero(arm):
    """det J_EXT = 0 (ratio 1 at q = 0) is singular for det_tol = 0 too: the typed error, not an inf or NaN step."""
    coupling = finger_coupling(4, leader=2, follower=3, ratio=1.0)
    state, ref = batch(arm, np.zeros((1, 4)), np.zeros((1, 4))), random_batch(arm, 1)[1]
    ctl = controllers.make("extended_jacobian", Robot(arm), constraint=coupling, det_tol=0.0)
    with pytest.raises(SingularJacobianError, match=r"det J_EXT = -?0 \(\|det\| < 0\)"):
        ctl.resolve(state, ref)
