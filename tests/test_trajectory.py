"""The human-like reach (eqs 90-91) against its definition and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof.envs.core.trajectory import HumanLikeReach


def eq90_position_m(t: np.ndarray, x0, xk, T: float) -> np.ndarray:
    """Eqs 90-91 typed in from the paper, for scalar T and t of shape (k,)."""
    s = np.asarray(t)[:, None] / T
    alpha = 6 * s**2 - 8 * s**3 + 3 * s**4
    beta = s * (1 - s) ** 2
    x0, xk = np.asarray(x0), np.asarray(xk)
    return x0 + alpha * (xk - x0) + beta * np.array([0.0, 2.0, -1.0])


def test_defaults_are_the_paper_example():
    reach = HumanLikeReach()
    t = np.linspace(0.0, 1.0, 101)
    x, _, _ = reach(t)
    np.testing.assert_allclose(x, eq90_position_m(t, (1, 1, 1), (1.2, 0.6, 1.1), 1.0), atol=1e-14)
    np.testing.assert_allclose(x[0], [1.0, 1.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(x[-1], [1.2, 0.6, 1.1], atol=1e-15)


@pytest.mark.parametrize("duration_s", [0.5, 1.0, 2.5])
def test_endpoints_and_rest_at_the_end(duration_s):
    start, end = np.array([0.3, -0.2, 1.4]), np.array([1.1, 0.7, 0.2])
    reach = HumanLikeReach(start_m=start, end_m=end, duration_s=duration_s)
    x0, _, _ = reach(0.0)
    xk, vk, _ = reach(duration_s)
    np.testing.assert_allclose(x0, start, atol=1e-15)
    np.testing.assert_allclose(xk, end, atol=1e-14)
    np.testing.assert_allclose(vk, 0.0, atol=1e-14)  # the paper's v(T) = 0


@pytest.mark.parametrize("duration_s", [0.7, 1.0, 3.0])
def test_velocity_and_acceleration_match_finite_differences(duration_s):
    reach = HumanLikeReach(end_m=(0.9, 1.3, 0.4), duration_s=duration_s, bump_m=(0.2, 2.0, -1.0))
    t = np.linspace(0.02, 0.98, 49) * duration_s
    h = 1e-5 * duration_s
    x_plus, x_minus = reach(t + h)[0], reach(t - h)[0]
    x, v, a = reach(t)
    scale_v = np.max(np.abs(v)) + 1.0
    scale_a = np.max(np.abs(a)) + 1.0
    np.testing.assert_allclose(v, (x_plus - x_minus) / (2 * h), atol=1e-8 * scale_v)
    h2 = 1e-4 * duration_s
    x_plus, x_minus = reach(t + h2)[0], reach(t - h2)[0]
    np.testing.assert_allclose(a, (x_plus - 2 * x + x_minus) / h2**2, atol=1e-5 * scale_a)
    v_plus, v_minus = reach(t + h)[1], reach(t - h)[1]
    np.testing.assert_allclose(a, (v_plus - v_minus) / (2 * h), atol=1e-8 * scale_a)


def test_batch_broadcasting():
    starts = np.array([[1.0, 1.0, 1.0], [0.0, 0.5, 1.0]])
    ends = np.array([[1.2, 0.6, 1.1], [0.4, 0.1, 0.9]])
    durations = np.array([1.0, 2.0])
    batch = HumanLikeReach(start_m=starts, end_m=ends, duration_s=durations)
    t = np.array([0.3, 1.1])  # one time per batch member
    x, v, a = batch(t)
    assert x.shape == v.shape == a.shape == (2, 3)
    for b in range(2):
        one = HumanLikeReach(start_m=starts[b], end_m=ends[b], duration_s=durations[b])
        for got, want in zip((x[b], v[b], a[b]), one(t[b])):
            np.testing.assert_allclose(got, want, atol=1e-15)
    grid = batch(np.linspace(0, 1, 5)[:, None])[0]  # (time, batch, xyz)
    assert grid.shape == (5, 2, 3)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"duration_s": 0.0},
        {"duration_s": -1.0},
        {"duration_s": np.nan},
        {"start_m": (1.0, 2.0)},
        {"end_m": (1.0, np.inf, 0.0)},
        {"bump_m": np.zeros((2, 2))},
    ],
)
def test_bad_parameters_raise_value_error(kwargs):
    with pytest.raises(ValueError):
        HumanLikeReach(**kwargs)


def test_bad_time_raises_value_error():
    with pytest.raises(ValueError):
        HumanLikeReach()(np.array([0.1, np.nan]))


def test_paper_reach_starts_moving():
    # d beta / dt = (1 - 4 s + 3 s^2) / T is 1/T at s = 0 while alpha' (0) = 0, so eq 90 starts
    # with tip velocity (0, 2, -1) / T m/s: the arm at rest cannot follow it exactly at t = 0.
    for duration_s in (1.0, 2.0):
        _, v0, _ = HumanLikeReach(duration_s=duration_s)(0.0)
        np.testing.assert_allclose(v0, np.array([0.0, 2.0, -1.0]) / duration_s, atol=1e-15)
