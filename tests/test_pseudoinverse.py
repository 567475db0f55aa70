"""The weighted, damped pseudoinverse (eq 36) against its defining properties.

Independent truths: the identity J J_W^PI = I, optimality against random feasible
alternatives, the KKT conditions of ``min 1/2 x^T W x + c^T x  s.t.  J x = b``
and the damping switch (0 for a well-conditioned J, > 0 near a singular one).
"""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof.controllers.errors import ControllerInputError
from arm4dof.controllers.pseudoinverse import WeightedPinv

B, M, N = 64, 3, 4


def random_spd(rng: np.random.Generator, n: int, batch: int) -> np.ndarray:
    """Random SPD matrices with eigenvalues in [0.1, 10], ``(batch, n, n)``."""
    q, _ = np.linalg.qr(rng.normal(size=(batch, n, n)))
    eig = 10.0 ** rng.uniform(-1, 1, (batch, n))
    return np.einsum("bij,bj,bkj->bik", q, eig, q)


def well_conditioned_jac(rng: np.random.Generator, batch: int) -> np.ndarray:
    """Random ``(batch, 3, 4)`` Jacobians whose singular values are all >= 0.5."""
    u, _ = np.linalg.qr(rng.normal(size=(batch, M, M)))
    v, _ = np.linalg.qr(rng.normal(size=(batch, N, N)))
    s = rng.uniform(0.5, 2.0, (batch, M))
    return np.einsum("bij,bj,bkj->bik", u, s, v[:, :, :M])


def null_basis(jac: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the null space of each J, ``(batch, n, n - m)``, from the SVD."""
    _, _, vt = np.linalg.svd(jac)
    return np.swapaxes(vt[:, M:, :], 1, 2)


def cost(x: np.ndarray, w: np.ndarray, c: np.ndarray) -> np.ndarray:
    """1/2 x^T W x + c^T x, batched."""
    return 0.5 * np.einsum("...i,...ij,...j->...", x, w, x) + np.einsum("...i,...i->...", c, x)


@pytest.fixture()
def problem() -> dict[str, np.ndarray]:
    """A batch of well-conditioned problems with a tight solver (no damping)."""
    rng = np.random.default_rng(7)
    return dict(jac=well_conditioned_jac(rng, B), w=random_spd(rng, N, B),
                b=rng.normal(size=(B, M)), c=rng.normal(size=(B, N)))


def test_j_times_pinv_is_identity(problem):
    pinv = WeightedPinv()
    cols = []
    for k in range(M):
        e = np.zeros((B, M))
        e[:, k] = 1.0
        res = pinv.solve(problem["jac"], problem["w"], e)
        assert np.all(res.damping == 0.0)
        cols.append(res.x)
    j_pinv = np.stack(cols, axis=-1)  # (B, n, m): the columns J_W^PI e_k
    np.testing.assert_allclose(problem["jac"] @ j_pinv, np.broadcast_to(np.eye(M), (B, M, M)),
                               rtol=0, atol=1e-12)


def test_pinv_matches_explicit_formula_of_eq_36(problem):
    """J_W^PI = W^-1 J^T (J W^-1 J^T)^-1 with explicit inverses, as an independent reference."""
    jac, w, b = problem["jac"], problem["w"], problem["b"]
    winv = np.linalg.inv(w)
    jt = np.swapaxes(jac, 1, 2)
    ref = winv @ jt @ np.linalg.inv(jac @ winv @ jt)
    x = WeightedPinv().solve(jac, w, b).x
    np.testing.assert_allclose(x, np.einsum("bnm,bm->bn", ref, b), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("with_offset", [False, True])
def test_solution_beats_random_feasible_alternatives(problem, with_offset):
    jac, w, b = problem["jac"], problem["w"], problem["b"]
    c = problem["c"] if with_offset else np.zeros((B, N))
    x = WeightedPinv().solve(jac, w, b, offset=c if with_offset else None).x
    best = cost(x, w, c)
    basis = null_basis(jac)
    rng = np.random.default_rng(1)
    for scale in (1e-4, 1e-2, 1.0, 100.0):
        z = scale * rng.normal(size=(200, B, N - M))
        alt = x + np.einsum("bnk,sbk->sbn", basis, z)
        np.testing.assert_allclose(np.einsum("bmn,sbn->sbm", jac, alt), np.broadcast_to(b, (200, B, M)),
                                   atol=1e-9 * max(scale, 1.0))
        assert np.all(cost(alt, w[None], c[None]) >= best - 1e-12 * (1 + np.abs(best)))


@pytest.mark.parametrize("with_offset", [False, True])
def test_kkt_conditions_hold(problem, with_offset):
    """Stationarity W x + c = J^T lambda and feasibility J x = b, with PinvResult.multiplier."""
    jac, w, b = problem["jac"], problem["w"], problem["b"]
    c = problem["c"] if with_offset else np.zeros((B, N))
    res = WeightedPinv().solve(jac, w, b, offset=c if with_offset else None)
    assert res.multiplier.shape == (B, M)
    stationarity = np.einsum("bij,bj->bi", w, res.x) + c - np.einsum("bmn,bm->bn", jac, res.multiplier)
    np.testing.assert_allclose(stationarity, 0.0, atol=1e-9)
    np.testing.assert_allclose(np.einsum("bmn,bn->bm", jac, res.x), b, atol=1e-9)


def test_a_shared_2d_weight_equals_the_broadcast_batch(problem):
    jac, w, b = problem["jac"], problem["w"][0], problem["b"]
    pinv = WeightedPinv()
    np.testing.assert_allclose(pinv.solve(jac, w, b).x, pinv.solve(jac, np.broadcast_to(w, (B, N, N)), b).x,
                               rtol=1e-13, atol=1e-13)


def test_damping_is_zero_away_from_and_positive_near_a_singularity():
    rng = np.random.default_rng(3)
    pinv = WeightedPinv(threshold=0.04, max_damping=0.04)
    u, _ = np.linalg.qr(rng.normal(size=(M, M)))
    v, _ = np.linalg.qr(rng.normal(size=(N, N)))
    sigmas = np.array([[1.0, 0.8, s] for s in (1.0, 0.1, 0.041, 0.03, 1e-3, 1e-8, 0.0)])
    jac = np.einsum("ij,bj,kj->bik", u, sigmas, v[:, :M])
    b = rng.normal(size=(len(sigmas), M))
    res = pinv.solve(jac, np.eye(N), b)
    np.testing.assert_allclose(res.sigma_min, sigmas.min(axis=1), atol=1e-7)  # sqrt of an eigenvalue: ~1e-8 floor
    assert np.all(res.damping[:3] == 0.0)
    assert np.all(res.damping[3:] > 0.0)
    assert np.all(np.diff(res.damping[3:]) >= -1e-15)  # more damping the closer to singular
    assert np.all(res.damping <= 0.04**2 + 1e-15)
    # Damping keeps the solution finite and bounded even at sigma = 0.
    assert np.all(np.isfinite(res.x))
    # With W = I, |x| <= |b| max_s s / (s^2 + lambda^2) <= |b| / (2 lambda) (DLS bound).
    damped = res.damping > 0
    bound = np.linalg.norm(b[damped], axis=1) / (2 * np.sqrt(res.damping[damped]))
    assert np.all(np.linalg.norm(res.x[damped], axis=1) <= bound * (1 + 1e-9))


@pytest.mark.parametrize("shared", [True, False], ids=["shared-W", "batched-W"])
def test_damping_follows_its_formula_with_lapack_eigenvalues(shared):
    """lambda^2 = (1 - min(sigma / threshold, 1)^2) max_damping^2 with sigma^2 the least eigenvalue of
    J W^-1 J^T from LAPACK: the shared-W kernel finds it by Jacobi rotations, the batched-W path by eigvalsh."""
    rng = np.random.default_rng(11)
    threshold, max_damping = 0.04, 0.05
    sigmas = np.array([[1.0, 0.5, s] for s in (0.039, 0.02, 0.01, 1e-3, 1e-5, 0.0)]
                      + [[0.03, 0.03, 0.03], [1.0, 0.02, 0.02 + 1e-9], [1.0, 1e-4, 1e-4 + 1e-12]])  # clusters
    u, _ = np.linalg.qr(rng.normal(size=(M, M)))
    v, _ = np.linalg.qr(rng.normal(size=(N, N)))
    jac = np.einsum("ij,bj,kj->bik", u, sigmas, v[:, :M])
    w = np.diag(rng.uniform(0.5, 2.0, N))
    weight = w if shared else np.broadcast_to(w, (len(jac), N, N))
    res = WeightedPinv(threshold=threshold, max_damping=max_damping).solve(jac, weight, rng.normal(size=(len(jac), M)))
    winv = np.linalg.inv(w)
    lam = np.linalg.eigvalsh(np.einsum("bmi,ij,bnj->bmn", jac, winv, jac))[:, 0]
    ratio = np.minimum(np.sqrt(np.clip(lam, 0.0, None)) / threshold, 1.0)
    np.testing.assert_allclose(res.damping, (1.0 - ratio**2) * max_damping**2, rtol=0, atol=1e-14)
    assert np.all(res.damping > 0)


def test_damped_solution_is_the_damped_least_squares_minimiser():
    """Near a singularity x minimises |J x - b|^2 + lambda^2 x^T W x (W = I), the DLS criterion."""
    rng = np.random.default_rng(5)
    u, _ = np.linalg.qr(rng.normal(size=(M, M)))
    v, _ = np.linalg.qr(rng.normal(size=(N, N)))
    jac = (u @ np.diag([1.0, 0.5, 1e-3]) @ v[:, :M].T)[None]
    b = rng.normal(size=(1, M))
    res = WeightedPinv().solve(jac, np.eye(N), b)
    lam2 = res.damping[0]
    assert lam2 > 0
    ref = np.linalg.solve(jac[0].T @ jac[0] + lam2 * np.eye(N), jac[0].T @ b[0])
    np.testing.assert_allclose(res.x[0], ref, rtol=1e-8, atol=1e-10)


def test_a_weight_that_is_not_positive_definite_is_refused(problem):
    with pytest.raises(ControllerInputError, match="W must be positive definite"):
        WeightedPinv().solve(problem["jac"], -np.eye(N), problem["b"])
    batched = np.broadcast_to(np.diag([1.0, 1.0, 1.0, -1.0]), (B, N, N))
    with pytest.raises(ControllerInputError, match="W must be positive definite"):
        WeightedPinv().solve(problem["jac"], batched, problem["b"])


@pytest.mark.parametrize("option", ["threshold", "max_damping"])
@pytest.mark.parametrize("value", [0.0, -1.0, np.nan])
def test_options_must_be_positive(option, value):
    with pytest.raises(ControllerInputError, match=rf"^{option} must be finite and > 0"):
        WeightedPinv(**{option: value})
