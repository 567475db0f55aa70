"""The batched small-matrix kernels of arm4dof.controllers.linalg against LAPACK (numpy.linalg)."""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof.controllers.linalg import (cho_inverse, cho_solve, cholesky, gram3_inverse, half_quadratic, inverse_lower, matvec,
                                solve_lower, solve_lower_t,
                                outside_unit, sym3_inverse)

B = 64


def spd(rng: np.random.Generator, n: int, cond: float = 1e3) -> np.ndarray:
    """Random SPD ``(B, n, n)`` with eigenvalues spread over [1/cond, 1]."""
    q, _ = np.linalg.qr(rng.normal(size=(B, n, n)))
    eig = np.geomspace(1.0 / cond, 1.0, n) * rng.uniform(0.5, 2.0, size=(B, 1))
    return np.einsum("bij,bj,bkj->bik", q, eig, q)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6])
def test_cholesky_and_solves_match_lapack(n):
    rng = np.random.default_rng(n)
    a, rhs = spd(rng, n), rng.normal(size=(B, n, 2))
    chol = cholesky(a)
    np.testing.assert_allclose(chol, np.linalg.cholesky(a), atol=1e-12)
    np.testing.assert_allclose(inverse_lower(chol), np.linalg.inv(chol), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(cho_solve(chol, rhs), np.linalg.solve(a, rhs), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(cho_inverse(chol), np.linalg.inv(a), rtol=1e-9, atol=1e-9)


def test_sym3_inverse_matches_lapack_and_reads_only_the_lower_triangle():
    rng = np.random.default_rng(7)
    a = spd(rng, 3)
    expected = np.linalg.inv(a)
    np.testing.assert_allclose(sym3_inverse(a), expected, rtol=1e-10, atol=1e-10)
    upper = np.triu_indices(3, 1)
    garbage = a.copy()
    garbage[:, upper[0], upper[1]] = rng.normal(size=(B, 3))  # the upper triangle is never read
    np.testing.assert_allclose(sym3_inverse(garbage), expected, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(np.einsum("bij,bjk->bik", sym3_inverse(a), a), np.broadcast_to(np.eye(3), a.shape),
                               atol=1e-10)


def test_sym3_inverse_of_a_singular_matrix_is_not_finite_and_does_not_raise():
    v = np.array([[1.0, 2.0, 3.0]])
    a = np.stack([v.T @ v, np.zeros((3, 3))])  # rank 1 and rank 0
    with np.errstate(all="raise"):  # sym3_inverse silences its own division
        inv = sym3_inverse(a)
    assert not np.isfinite(inv).all(axis=(1, 2)).any()


def test_sym3_inverse_refuses_other_sizes():
    with pytest.raises(ValueError, match=r"\(B, 3, 3\)"):
        sym3_inverse(np.eye(4)[None])


def test_matvec_is_the_batched_product():
    rng = np.random.default_rng(2)
    a, x = rng.normal(size=(B, 3, 5)), rng.normal(size=(B, 5))
    np.testing.assert_allclose(matvec(a, x), (a @ x[..., None])[..., 0], rtol=1e-13, atol=1e-13)


def test_gram3_inverse_is_the_weighted_gram_matrix_its_inverse_and_trace():
    rng = np.random.default_rng(5)
    jac, w = rng.normal(size=(B, 3, 4)), spd(rng, 4)[0]
    a = jac @ np.linalg.inv(w)
    gram, inv, trace, outside = gram3_inverse(a, jac)
    expected = a @ np.swapaxes(jac, 1, 2)
    np.testing.assert_allclose(gram, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(gram, np.swapaxes(gram, 1, 2))  # mirrored exactly
    np.testing.assert_allclose(inv, np.linalg.inv(expected), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(trace, np.trace(np.linalg.inv(expected), axis1=1, axis2=2), rtol=1e-9)
    np.testing.assert_array_equal(outside, ~((trace > 0) & (trace < 1)))


def test_gram3_inverse_flags_where_the_scaled_trace_leaves_the_unit_interval():
    jac = np.zeros((4, 3, 4))
    jac[:, [0, 1, 2], [0, 1, 2]] = [[1.0], [0.5], [1e-9], [np.nan]]  # G = diag(s^2): tr(G^-1) = 3 / s^2
    outside = gram3_inverse(jac, jac, bound=0.25)[3]
    np.testing.assert_array_equal(outside, [False, True, True, True])  # 0.75, 3, huge, NaN


def test_outside_unit_is_the_test_gram3_inverse_applies_for_other_task_sizes():
    trace = np.array([0.5, 0.0, 1.0, -1.0, np.nan, 2.0, 3.9, np.inf])
    np.testing.assert_array_equal(outside_unit(trace, 1.0), [False, True, True, True, True, True, True, True])
    np.testing.assert_array_equal(outside_unit(trace, 0.25), [False, True, False, True, True, False, False, True])
    jac = np.random.default_rng(2).normal(size=(16, 3, 4)) * np.geomspace(1e-3, 1.0, 16)[:, None, None]
    _, _, trace3, outside = gram3_inverse(jac, jac, bound=0.01)
    np.testing.assert_array_equal(outside, outside_unit(trace3, 0.01))
    assert outside.any() and not outside.all()


def test_gram3_inverse_refuses_other_shapes():
    with pytest.raises(ValueError, match=r"two \(B, 3, n\)"):
        gram3_inverse(np.ones((2, 4, 4)), np.ones((2, 4, 4)))
    with pytest.raises(ValueError, match=r"two \(B, 3, n\)"):
        gram3_inverse(np.ones((2, 3, 4)), np.ones((2, 3, 5)))


def test_half_quadratic_is_half_x_w_x():
    rng = np.random.default_rng(6)
    x, w = rng.normal(size=(B, 4)), spd(rng, 4)[0]
    np.testing.assert_allclose(half_quadratic(x, w), 0.5 * np.einsum("bi,ij,bj->b", x, w, x), rtol=1e-12)


def test_one_shared_factor_solves_like_its_broadcast_copy():
    """A ``(n, n)`` L (one factor for the batch) gives what the same L repeated per member gives."""
    rng = np.random.default_rng(7)
    chol = np.linalg.cholesky(spd(rng, 4)[0])
    rhs = rng.normal(size=(B, 4, 3))
    stacked = np.broadcast_to(chol, (B, 4, 4))
    assert np.array_equal(solve_lower(chol, rhs), solve_lower(stacked, rhs))
    assert np.array_equal(solve_lower_t(chol, rhs), solve_lower_t(stacked, rhs))
    np.testing.assert_allclose(cho_solve(chol, rhs), np.linalg.solve(chol @ chol.T, rhs), rtol=1e-9, atol=1e-9)


def test_a_matrix_that_is_not_positive_definite_gives_nan_from_its_first_bad_pivot():
    chol = cholesky(np.array([[[4.0, 2.0, 0.0], [2.0, 0.5, 0.0], [0.0, 0.0, 1.0]]]))  # 0.5 - 1^2 < 0
    assert chol[0, 0, 0] == 2.0 and chol[0, 1, 0] == 1.0 and chol[0, 2, 0] == 0.0
    assert np.isnan(chol[0, 1:, 1:][np.tril_indices(2)]).all()  # the bad pivot and every entry after it


def test_jacobi_least_eigenvalue_matches_lapack_for_any_size_and_spectrum():
    """``sym_min_eigenvalue`` (cyclic Jacobi, _small.pxd) against LAPACK's eigvalsh: random symmetric
    matrices of sizes 1-6, indefinite ones, and ones with two tiny clustered eigenvalues (where the 3x3
    closed form loses digits), to rounding of the largest entry; only the lower triangle is read."""
    from arm4dof.controllers import _pinv

    rng = np.random.default_rng(41)
    for n in range(1, 7):
        x = rng.normal(size=(50, n, n))
        sym = x + np.swapaxes(x, 1, 2)  # indefinite
        q = np.linalg.qr(rng.normal(size=(50, n, n)))[0]
        spectrum = np.sort(10.0 ** rng.uniform(-9, 1, size=(50, n)), axis=1)
        spectrum[:, :2] = spectrum[:, :1] * (1 + 1e-3 * rng.random((50, 1)))[:, :min(n, 2)]
        clustered = np.einsum("bij,bj,bkj->bik", q, spectrum, q)
        for a in (sym, clustered):
            want = np.linalg.eigvalsh(a)[:, 0]
            upper_garbage = a + np.triu(rng.normal(size=(n, n)), 1)  # the strict upper triangle is never read
            got = _pinv.sym_min_eigenvalue(np.ascontiguousarray(upper_garbage))
            scale = np.abs(a).max(axis=(1, 2))
            assert np.all(np.abs(got - want) <= 1e-14 * scale), (n, np.max(np.abs(got - want) / scale))


def test_jacobi_least_eigenvalue_of_a_nan_matrix_is_nan():
    from arm4dof.controllers import _pinv

    a = np.eye(4)[None].copy()
    a[0, 2, 1] = np.nan
    assert np.isnan(_pinv.sym_min_eigenvalue(a)[0])
    assert _pinv.sym_min_eigenvalue(np.full((1, 1, 1), 3.0))[0] == 3.0
