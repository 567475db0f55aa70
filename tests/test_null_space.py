"""Null-space damping of the acceleration criterion (eq 63 + damping) over repeated motions.

The task is a sinusoid back and forth along a fixed direction, 5 cycles. As the task
is periodic, any growth is self-motion: measured as the W-self-motion of qd (the part of
qd that J_W^PI J qd does not explain) and as the joint drift q(kT) - q(0).
Without damping (eq 63 as printed) both grow cycle after cycle; with it they stay bounded.
"""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof.experiments.plot_null_space import run_cycles


@pytest.fixture(scope="module")
def runs(arm) -> dict[float, dict[str, np.ndarray]]:
    return {kn: run_cycles(arm, null_damping=kn) for kn in (0.0, 10.0)}


def test_both_track_the_task(runs):
    for out in runs.values():
        assert out["tip_error_m"].max() < 1e-3
        assert not out["saturated"].any()


def test_self_motion_grows_without_null_space_damping(runs):
    peaks = runs[0.0]["peak_self_motion"]
    assert len(peaks) >= 5
    assert np.all(np.diff(peaks) > 0), peaks
    assert peaks[-1] > 3.0 * peaks[0], peaks
    drift = runs[0.0]["drift_rad"]
    assert np.all(np.diff(drift) > 0) and drift[-1] > 0.1, drift


def test_self_motion_stays_bounded_with_null_space_damping(runs):
    peaks, undamped = runs[10.0]["peak_self_motion"], runs[0.0]["peak_self_motion"]
    assert peaks.max() < 1.2 * peaks.min(), peaks
    assert peaks[-1] < 0.1 * undamped[-1]
    assert runs[10.0]["drift_rad"][-1] < 0.1 * runs[0.0]["drift_rad"][-1]
