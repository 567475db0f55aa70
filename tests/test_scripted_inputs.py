"""Inputs a researcher scripting with the controllers and the core can give, refused by name before a run.

Each case once passed its check and gave NaN voltages, a silently diverged run or an untyped error.
"""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof.envs.core import BatchStepper, ReachTask
from arm4dof.errors import UsageError


@pytest.mark.parametrize("option", ["q0_rad", "qd0_rad_s"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_given_start_that_is_not_finite_is_refused_by_name(arm, option, bad) -> None:
    value = np.zeros(4)
    value[1] = bad
    with pytest.raises(UsageError, match=f"{option} must be finite"):
        ReachTask(timestep_s=arm.opt.timestep, **{option: value})
    task = ReachTask(timestep_s=arm.opt.timestep, batch_size=2)
    with pytest.raises(UsageError, match=f"{option} must be finite"):
        task.set_members([1], start_m=(1.0, 1.0, 1.0), end_m=(1.2, 0.6, 1.1), duration_s=1.0, **{option: value})


@pytest.mark.parametrize("nthread", [float("nan"), 2.5, "2", True, None])
def test_a_batch_stepper_needs_an_integer_thread_count(arm, nthread) -> None:
    with pytest.raises(UsageError, match="nthread must be an integer"):
        BatchStepper(arm, 2, nthread=nthread)
