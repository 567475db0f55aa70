"""TraceSink: one simulation's samples, the same whether its arrays were made to size or grown."""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.envs.core import DataStepper, ReachTask, Rollout, TraceSink
from arm4dof.errors import UsageError


class _Copies:
    """Each sample's raw values, copied as they come: what a trace must hold."""

    def __init__(self) -> None:
        self.rows: list[dict] = []

    def __call__(self, record) -> None:
        s, r = record.state, record.result
        self.rows.append({"time_s": float(s.time_s[0]), "q_rad": s.q[0].copy(), "qd_rad_s": s.qd[0].copy(),
                          "current_a": s.current_a[0].copy(), "tip_m": s.tip_m[0].copy(),
                          "ref_m": record.ref.x_m[0].copy(), "voltage_v": r.voltage_v[0].copy(),
                          "torque_nm": r.torque_nm[0].copy(), "saturated": np.array(r.saturated[0]),
                          "mass": s.mass[0].copy()})


@pytest.fixture(scope="module")
def run():
    """A 0.3 s reach of the velocity criterion traced two ways, made to size and grown from 7 rows
    (six doublings), and each sample's values copied as they came."""
    model = load_model()
    robot = controllers.Robot(model)
    task = ReachTask(timestep_s=model.opt.timestep, duration_s=0.3)
    sized, grown, copies = TraceSink(robot, n_steps=int(task.n_steps[0])), TraceSink(robot), _Copies()
    grown.FIRST_ROWS = 7
    Rollout(DataStepper(model, robot), task, controllers.make("velocity", robot), sinks=[sized, grown, copies]).run()
    return robot, task, sized.trace(), grown.trace(), copies.rows


def test_every_sample_is_kept_whether_the_arrays_were_made_to_size_or_grown(run) -> None:
    robot, task, sized, grown, rows = run
    assert len(rows) == int(task.n_steps[0]) + 1 == len(sized.time_s) == len(grown.time_s)
    for trace in (sized, grown):
        for key in ("time_s", "q_rad", "qd_rad_s", "tip_m", "ref_m", "voltage_v", "torque_nm", "saturated"):
            np.testing.assert_array_equal(getattr(trace, key), np.array([row[key] for row in rows]), err_msg=key)
        np.testing.assert_array_equal(trace.current_a, np.clip([row["current_a"] for row in rows],
                                                               -robot.current_limit_a, robot.current_limit_a))
        energy = [0.5 * row["qd_rad_s"] @ row["mass"] @ row["qd_rad_s"] for row in rows]  # eq 41
        np.testing.assert_allclose(trace.kinetic_energy_j, energy, rtol=1e-15, atol=0)
    np.testing.assert_allclose(sized.time_s, np.arange(len(rows)) * task.timestep_s, rtol=0, atol=1e-12)


def test_a_trace_taken_half_way_holds_the_samples_so_far_in_arrays_of_its_own(run) -> None:
    robot, task, _, _, rows = run
    sink = TraceSink(robot, n_steps=int(task.n_steps[0]))
    half = []

    def take_half(record) -> None:
        if record.step[0] == 149:
            half.append(sink.trace())
            half[0].q_rad[:] = np.nan  # the caller's arrays: writing them must not reach the sink's
    Rollout(DataStepper(robot.model, robot), task, controllers.make("velocity", robot),
            sinks=[sink, take_half]).run()
    assert len(half[0].time_s) == 150
    np.testing.assert_array_equal(sink.trace().q_rad, np.array([row["q_rad"] for row in rows]))


def test_a_trace_of_no_sample_is_empty() -> None:
    trace = TraceSink(controllers.Robot(load_model())).trace()
    assert trace.time_s.shape == (0,) and trace.q_rad.size == 0


@pytest.mark.parametrize("n_steps", [20.0, np.float64(20), -1, True, "20"])
def test_a_bad_n_steps_is_refused_when_the_sink_is_made_naming_it(n_steps) -> None:
    # Not at the first sample, mid-rollout, as numpy's TypeError of an array of 21.0 rows.
    with pytest.raises(UsageError, match="n_steps"):
        TraceSink(controllers.Robot(load_model()), n_steps=n_steps)


def test_an_integer_n_steps_of_numpy_is_taken(run) -> None:
    robot, task, sized, _, _ = run
    sink = TraceSink(robot, n_steps=task.n_steps[0])  # np.int64, as a task holds it
    Rollout(DataStepper(robot.model, robot), task, controllers.make("velocity", robot), sinks=[sink]).run()
    np.testing.assert_array_equal(sink.trace().q_rad, sized.q_rad)
