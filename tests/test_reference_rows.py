"""Reference rows read at their own row stride: a reach broadcast to the batch (stride 0), rows taken every other
one from a bigger array and C-ordered copies give every criterion, the tip feedback and the metrics the same
bits, and the broadcast rows reach the kernels uncopied."""

from __future__ import annotations

import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.compiled import as_ref_rows, kernels
from arm4dof.controllers.reference import Reference
from arm4dof.controllers.robot import Robot
from arm4dof.envs.core import BatchStepper, MetricsSink, ReachTask, Rollout, StartNoise
from arm4dof.envs.core.rollout import StepRecord

from test_step_in_one_call import assert_same_results

B = 5


@pytest.fixture(scope="module")
def robot():
    return Robot(load_model())


def rollout(robot, name):
    stepper = BatchStepper(robot.model, B, nthread=1, robot=robot)
    task = ReachTask(timestep_s=robot.model.opt.timestep, batch_size=B)
    return Rollout(stepper, task, controllers.make(name, robot), noise=StartNoise(q_rad=0.1, qd_rad_s=0.5))


def c_ordered(ref: Reference) -> Reference:
    return Reference(*(np.ascontiguousarray(v) for v in (ref.x_m, ref.xd_m_s, ref.xdd_m_s2)))


def every_other_row(ref: Reference) -> Reference:
    """The same rows, each the even row of a (2B, 3) array whose odd rows are NaN (a kernel reading them at
    stride 3 would see NaN)."""
    out = []
    for v in (ref.x_m, ref.xd_m_s, ref.xdd_m_s2):
        big = np.full((2 * B, 3), np.nan)
        big[::2] = v
        out.append(big[::2])
    return Reference(*out)


@pytest.mark.parametrize("ends_step", [True, False])
@pytest.mark.parametrize("name", sorted(controllers.CONTROLLERS))
def test_every_criterion_reads_broadcast_strided_and_c_rows_alike(robot, name, ends_step):
    run = rollout(robot, name)
    run.policy.ENDS_STEP = run.policy.ENDS_STEP and ends_step
    twins = [controllers.make(name, robot) for _ in range(2)]  # fed the same states: geometric's q_r moves alike
    for twin in twins:
        twin.ENDS_STEP = twin.ENDS_STEP and ends_step
    run.start()
    for _ in range(40):
        record = run.control()
        assert record.ref.x_m.strides[0] == 0  # one reach for the batch: the task's rows are broadcast views
        assert_same_results(record.result, twins[0](record.state, c_ordered(record.ref)))
        assert_same_results(record.result, twins[1](record.state, every_other_row(record.ref)))
        run.advance()
    assert not run.diverged.any()


def test_members_with_their_own_rows_are_read_at_the_stride(robot):
    """Rows that differ by member (no broadcast), at a stride of 6 floats, against their C-ordered copy."""
    run = rollout(robot, "velocity")
    run.start()
    state, ref = run.observe()
    shifted = Reference(*(v + np.arange(B)[:, None] * 1e-3 for v in (ref.x_m, ref.xd_m_s, ref.xdd_m_s2)))
    one, other = (controllers.make("velocity", robot) for _ in range(2))
    assert_same_results(one(state, shifted), other(state, every_other_row(shifted)))
    feedback = kernels("controllers._feedback")
    args = (np.ascontiguousarray(state.tip_m), np.ascontiguousarray(state.tip_velocity_m_s), 1e-3, 50.0, 30.0, 200.0)
    for a, b in zip(feedback.task_commands(*c_ordered(shifted).rows(), *args),
                    feedback.task_commands(*every_other_row(shifted).rows(), *args)):
        assert np.array_equal(a, b)


def test_metrics_of_broadcast_and_c_rows_are_equal(robot):
    run = rollout(robot, "velocity")
    sinks = [MetricsSink.for_task(run.task, robot) for _ in range(2)]
    run.start()
    for _ in range(30):
        record = run.control()
        sinks[0](record)
        sinks[1](StepRecord(record.step, record.state, c_ordered(record.ref), record.result, record.diverged))
        run.advance()
    assert repr(sinks[0].metrics()) == repr(sinks[1].metrics())  # repr: every float's bits, NaN equal to NaN


def test_broadcast_rows_are_not_copied_and_other_layouts_are():
    row = np.array([0.1, 0.2, 0.3])
    broadcast = np.broadcast_to(row, (B, 3))
    assert as_ref_rows(broadcast) is broadcast
    fortran = np.asfortranarray(np.arange(3.0 * B).reshape(B, 3))  # entries of a row B floats apart
    copied = as_ref_rows(fortran)
    assert copied is not fortran and copied.flags.c_contiguous and np.array_equal(copied, fortran)
    assert Reference(broadcast, broadcast, broadcast).rows()[0] is broadcast


@pytest.mark.parametrize("bad, match", [(np.zeros((B, 3), dtype=np.float32), "x_ref must be a float64"),
                                        (np.asfortranarray(np.zeros((B, 3))), "adjacent entries"),
                                        (np.zeros((B + 1, 3)), "x_ref must have 5 entries")])
def test_a_kernel_names_reference_rows_it_cannot_read(robot, bad, match):
    run = rollout(robot, "velocity")
    run.start()
    state, ref = run.observe()
    feedback = kernels("controllers._feedback")
    with pytest.raises((TypeError, ValueError), match=match):
        feedback.task_commands(bad, *ref.rows()[1:], np.ascontiguousarray(state.tip_m),
                               np.ascontiguousarray(state.tip_velocity_m_s), 1e-3, 1.0, 1.0, 1.0)


def unaligned(value: np.ndarray) -> np.ndarray:
    """A C-ordered float64 copy of ``value`` one byte into a buffer (numpy's ``aligned`` flag False), as
    ``np.frombuffer`` at an odd offset makes it."""
    out = np.frombuffer(bytearray(value.nbytes + 1), dtype=np.float64, offset=1, count=value.size).reshape(value.shape)
    out[...] = value
    assert not out.flags.aligned and out.flags.c_contiguous
    return out


def test_unaligned_rows_are_copied_and_read_alike(robot):
    """C-ordered rows that are not aligned are what as_c_float64 passes uncopied: the reference rows get an
    aligned copy, so every criterion and the metrics sink read them as their aligned twin."""
    run = rollout(robot, "velocity")
    run.start()
    state, ref = run.observe()
    moved = Reference(*(unaligned(np.ascontiguousarray(v)) for v in (ref.x_m, ref.xd_m_s, ref.xdd_m_s2)))
    assert all(r.flags.aligned for r in moved.rows())
    for name in sorted(controllers.CONTROLLERS):
        one, other = (controllers.make(name, robot) for _ in range(2))
        assert_same_results(one(state, c_ordered(ref)), other(state, moved))
    sinks = [MetricsSink.for_task(run.task, robot) for _ in range(2)]
    args = (np.ascontiguousarray(state.tip_m), np.zeros((B, robot.gear.size)), np.asarray(state.q),
            np.zeros((B, robot.nv)), np.zeros((B, robot.gear.size)), np.zeros((B, robot.gear.size), dtype=bool))
    for sink, x_ref in zip(sinks, (np.ascontiguousarray(ref.x_m), moved.x_m)):
        sink.add(np.zeros(B, dtype=np.int64), x_ref, *args)
    assert repr(sinks[0].metrics()) == repr(sinks[1].metrics())


@pytest.mark.parametrize("bad, match", [(unaligned(np.zeros((B, 3))), r"aligned.*\(aligned: False"),
                                        (np.zeros((B, 3), dtype=">f8"), r"native byte order.*>f8")])
def test_a_kernel_says_why_it_cannot_read_rows_of_float64(robot, bad, match):
    """Float64 rows of adjacent entries that are unaligned or byte-swapped: the message says which."""
    run = rollout(robot, "velocity")
    run.start()
    state, ref = run.observe()
    feedback = kernels("controllers._feedback")
    with pytest.raises(TypeError, match="x_ref must be .*" + match):
        feedback.task_commands(bad, *ref.rows()[1:], np.ascontiguousarray(state.tip_m),
                               np.ascontiguousarray(state.tip_velocity_m_s), 1e-3, 1.0, 1.0, 1.0)
