"""The compiled kernels of the simulation core and the environments' scoring, at their Python wrappers.

A kernel reads C-ordered arrays through raw pointers; the wrappers hand it what the rollout produces,
whatever its layout: a chunk of runs of one reach gets broadcast reference rows, a batch's ctrl and
warning counters are strided views. A wrong array at a kernel itself is a TypeError naming it (a
campaign chunk whose batch raised was simulated again run by run, which hid the first such case).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from arm4dof.envs.core import _metrics, _rollout
from arm4dof.envs.core.metrics import MetricsSink
from arm4dof.experiments.campaign import batch_runner
from arm4dof.experiments.campaign.runspec import RunSpec


def _sink_metrics(strided: bool) -> list[dict]:
    """Metrics of 3 samples of 2 simulations, their reference rows broadcast and the voltages strided or not."""
    sink = MetricsSink([2, 2], 1e-3, n_joints=2, n_motors=2, current_limit_a=[4.0, 4.0])
    rng = np.random.default_rng(3)
    for k in range(3):
        x_ref = np.broadcast_to(rng.normal(size=3), (2, 3))
        tip, current, q, torque = rng.normal(size=(2, 3)), 3 * rng.normal(size=(2, 2)), rng.normal(size=(2, 2)), \
            rng.normal(size=(2, 2))
        voltage = rng.normal(size=(2, 2, 2))[:, :, 0]
        saturated = np.zeros((2, 2), dtype=bool)
        if not strided:
            x_ref, voltage = x_ref.copy(), voltage.copy()
        sink.add(np.full(2, k), x_ref, tip, current, q, torque, voltage, saturated)
    return sink.metrics()


def test_the_sink_takes_broadcast_and_strided_arrays_with_the_same_bits() -> None:
    assert _sink_metrics(strided=True) == _sink_metrics(strided=False)


def test_a_chunk_of_one_reach_runs_as_one_batch(monkeypatch) -> None:
    """Two runs of one reach share broadcast reference rows; the chunk must not fall back to runs alone."""
    batches = []
    original = batch_runner._rollout
    monkeypatch.setattr(batch_runner, "_rollout", lambda model, robot, runs, *a: batches.append(len(runs)) or
                        original(model, robot, runs, *a))
    run = RunSpec(run_id="a", controller="velocity", duration_s=0.003, mcap=False)
    rows = batch_runner.run_chunk([run, dataclasses.replace(run, run_id="b")], nthread=1, split=False)
    assert [r["status"] for r in rows] == ["ok", "ok"] and batches == [2]
    assert rows[0]["max_tip_error_m"] == rows[1]["max_tip_error_m"]


def test_a_kernel_names_the_argument_of_the_wrong_kind() -> None:
    with pytest.raises(TypeError, match="step_count"):
        _rollout.tick(np.zeros(2), np.zeros(2), 1e-3, np.ones(2, dtype=bool))
    with pytest.raises(TypeError, match="clock_s must be writeable"):
        clock = np.zeros(2)
        clock.flags.writeable = False
        _rollout.tick(np.zeros(2, dtype=np.int64), clock, 1e-3, np.ones(2, dtype=bool))
    with pytest.raises(TypeError, match="buffer"):
        _metrics.add_energy(np.zeros(1), 1e-3, np.zeros((1, 2)), np.zeros((3, 2)), 0, np.ones(2))


def test_the_sink_reads_a_record_from_the_state_buffer_as_add_reads_arrays() -> None:
    """A rollout's record (fields read from the state's buffer by the kernels) and the same samples handed to
    ``add`` and the energy terms as arrays leave every accumulator with the same bits."""
    from arm4dof import controllers
    from arm4dof.assets import load_model
    from arm4dof.envs.core import BatchStepper, ReachTask, Rollout

    robot = controllers.Robot(load_model())
    task = ReachTask(timestep_s=robot.model.opt.timestep, batch_size=3, duration_s=[0.01, 0.02, 0.015])
    sink = MetricsSink.for_task(task, robot)
    twin = MetricsSink.for_task(task, robot)

    def by_arrays(record) -> None:
        s, r = record.state, record.result
        twin.add(record.step, record.ref.x_m, s.tip_m, s.current_a, s.q, r.torque_nm, r.voltage_v, r.saturated,
                 record.diverged)
        twin.energy.add(record.step, twin.diverged, s.current_a, s.q, s.qd, s.mass)

    rollout = Rollout(BatchStepper(robot.model, 3, nthread=1, robot=robot), task,
                      controllers.make("energy", robot), sinks=[sink, by_arrays])
    rollout.run()
    assert sink.peak_tau.any() and np.isfinite(sink.energy.ke_end).all()
    for name in ("max_sq", "sum_sq", "power_sum", "peak_tau", "peak_u", "peak_i", "saturated", "q_final"):
        np.testing.assert_array_equal(getattr(sink, name), getattr(twin, name), err_msg=name)
    for name in ("copper", "friction", "ke_start", "ke_end", "ind_start", "ind_end", "q_start"):
        np.testing.assert_array_equal(getattr(sink.energy, name), getattr(twin.energy, name), err_msg=name)
    assert sink.metrics() == twin.metrics()


@pytest.mark.parametrize("bad", ["x_ref", "torque", "u_prev", "i_max", "peak_i"])
def test_the_state_path_of_the_sink_refuses_an_array_of_the_wrong_shape_by_name(bad) -> None:
    """The kernel reads its arrays through raw pointers: an array whose shape does not fit the batch is a
    ValueError naming it, not a read or write past its end."""
    from arm4dof import controllers
    from arm4dof.assets import load_model
    from arm4dof.envs.core import BatchStepper

    robot = controllers.Robot(load_model())
    b, n = 3, robot.nv
    state = BatchStepper(robot.model, b, nthread=1, robot=robot).state()
    sink = MetricsSink(np.full(b, 5), 1e-3, n_joints=n, n_motors=n, current_limit_a=robot.current_limit_a)
    args = {"x_ref": np.zeros((b, 3)), "torque": np.zeros((b, n)), "u_prev": sink._u_prev, "i_max": sink.current_limit_a,
            "peak_i": sink.peak_i}
    args[bad] = np.zeros((b + 1, 3)) if bad == "x_ref" else np.zeros((2 * n,)) if bad == "i_max" \
        else np.zeros((b, n + 1))
    with pytest.raises(ValueError, match=bad):
        _metrics.accumulate_state(np.zeros(b, dtype=np.int64), sink.n_steps, args["x_ref"], state.buffer,
                                  state.layout.offsets(b), args["torque"], np.zeros((b, n)),
                                  np.zeros((b, n), dtype=bool), args["i_max"], args["u_prev"], np.zeros(b, dtype=bool),
                                  sink.max_sq, sink.sum_sq, sink.power_sum, sink.peak_tau, sink.peak_u, args["peak_i"],
                                  sink.saturated, sink.q_final, sink.diverged, sink._flagged_prev, 0.0)
