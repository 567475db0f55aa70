"""A finished run's status from its metrics (``campaign.outcome.finished_row``), against numpy's own test of
every number in them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from arm4dof.experiments.campaign.outcome import DIVERGED_ERROR, finished_row
from arm4dof.experiments.campaign.runspec import RunSpec

RUN = RunSpec(run_id="r0", controller="velocity", duration_s=0.01)


def finite_metrics() -> dict:
    """Metrics of every kind a row holds: floats, ints, bools, lists of floats, a mapping of terms and arrays."""
    return {"max_tip_error_m": 1e-3, "q_final_rad": [0.1, -0.2, 0.3, 0.4], "saturated_steps": 3,
            "diverged": False, "energy_balance": {"electrical_j": 1.5, "residual_j": -1e-9},
            "peak_torque_nm": np.array([1.0, 2.0]), "peak_current_a": np.float64(0.5)}


def numbers(value) -> list[float]:
    """Every number of a metric, flattened (the independent truth)."""
    if isinstance(value, dict):
        value = list(value.values())
    return np.asarray(value, dtype=float).ravel().tolist()


def test_finite_metrics_make_an_ok_row() -> None:
    row = finished_row(RUN, finite_metrics(), None)
    assert (row["status"], row["error"]) == ("ok", "")


@pytest.mark.parametrize("key, index", [("max_tip_error_m", None), ("q_final_rad", 2), ("energy_balance", "residual_j"),
                                        ("peak_torque_nm", 1), ("peak_current_a", None)])
@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_one_non_finite_number_fails_the_row_naming_its_metric(key, index, bad) -> None:
    metrics = finite_metrics()
    if index is None:
        metrics[key] = type(metrics[key])(bad)
    else:
        metrics[key][index] = bad
    truth = [k for k, v in metrics.items() if not np.isfinite(numbers(v)).all()]
    row = finished_row(RUN, metrics, None)
    assert truth == [key]
    assert row["status"] == "failed" and f"but {key} did not" in row["error"]


def test_a_missing_number_fails_the_row_and_a_diverged_run_says_so() -> None:
    metrics = {**finite_metrics(), "q_final_rad": [0.1, None, 0.3, 0.4]}
    assert finished_row(RUN, metrics, None)["status"] == "failed"
    diverged = {**finite_metrics(), "diverged": True, "max_tip_error_m": math.nan}
    row = finished_row(RUN, diverged, None)
    assert (row["status"], row["error"]) == ("diverged", DIVERGED_ERROR)
