"""The campaign's batched runner against the single-simulation path of ``arm4dof run``.

``run_chunk`` steps many runs in ``mujoco.batch.Batch`` with one vectorised controller;
for the same run it must report what :func:`arm4dof.experiments.reach.run_reach` reports on one
``MjData``: the same rollout, the same state builder and the same metrics sink, so the same
bits, whatever the batch size, the split into overlapped halves, or the other runs' durations.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from arm4dof import controllers
from arm4dof.envs.core import BatchStepper, ReachTask, Rollout
from arm4dof.envs.core.metrics import METRIC_KEYS
from arm4dof.experiments.campaign import batch_runner
from arm4dof.experiments.campaign.batch_runner import MIN_SPLIT_RUNS, make_controller, run_chunk, scaled_model
from arm4dof.experiments.campaign.overlap import pieces
from arm4dof.experiments.campaign.runspec import RunSpec
from arm4dof.experiments.reach import run_reach

VECTORS = ("q_final_rad", "peak_torque_nm", "peak_voltage_v", "peak_current_a")
SCALARS = ("max_tip_error_m", "rms_tip_error_m", "electrical_energy_j")


def spec(controller: str, i: int = 0, **kw) -> RunSpec:
    """A run of the paper's example."""
    return RunSpec(run_id=f"{controller}-{i}", controller=controller, **kw)


def assert_same(a: dict, b: dict, rtol: float = 1e-9) -> None:
    """Metrics agree: scalars to ``rtol`` relative, vectors to ``rtol`` absolute."""
    for k in SCALARS:
        assert a[k] == pytest.approx(b[k], rel=rtol, abs=1e-12), k
    for k in VECTORS:
        np.testing.assert_allclose(a[k], b[k], rtol=0, atol=rtol * max(1.0, np.abs(b[k]).max()), err_msg=k)
    assert a["saturated_steps"] == b["saturated_steps"]


@pytest.mark.parametrize("name", sorted(controllers.CONTROLLERS))
def test_matches_run_reach_to_the_bit(name: str) -> None:
    """A run in a batch (with a shorter run beside it) reports exactly what run_reach reports."""
    runs = [spec(name, 0, duration_s=0.5), spec(name, 1, duration_s=0.3)]
    row = run_chunk(runs)[0]
    single = run_reach(name, duration_s=0.5).summary
    for key in METRIC_KEYS:
        assert row[key] == single[key], key
    assert not row["diverged"] and row["run_id"] == f"{name}-0"


def test_batch_of_one_equals_member_of_eight() -> None:
    """Batch size and the overlapped split do not change a run's numbers."""
    runs = [spec("acceleration", i, duration_s=0.2 + 0.02 * i, noise_rad=0.01, seed=i) for i in range(8)]
    eight = run_chunk(runs, split=True)
    for i in (0, 5):
        one = run_chunk([runs[i]])[0]
        assert_same(one, eight[i], rtol=1e-12)
        assert one["run_id"] == eight[i]["run_id"] == runs[i].run_id


def test_noise_is_seeded() -> None:
    """The same seed gives the same run; another seed another start."""
    a, b, c = run_chunk([spec("velocity", 0, duration_s=0.05, noise_rad=0.02, seed=s) for s in (1, 1, 2)])
    assert a["q_final_rad"] == b["q_final_rad"] and a["q_final_rad"] != c["q_final_rad"]


def test_mixed_groups_refused() -> None:
    """All runs of a chunk share one group."""
    with pytest.raises(AssertionError, match="group"):
        run_chunk([spec("velocity", 0), spec("energy", 1)])


def test_motor_scale_applies() -> None:
    """motor_scale multiplies R, K and the torque limit."""
    base, scaled = scaled_model(1.0), scaled_model(2.0)
    np.testing.assert_allclose(scaled.actuator_gainprm[:, :2], 2 * base.actuator_gainprm[:, :2])
    np.testing.assert_allclose(scaled.actuator_forcerange, 2 * base.actuator_forcerange)


def test_diverged_run_is_masked() -> None:
    """A run that blows up is flagged with NaN metrics; the rest of the chunk is unaffected."""
    runs = [spec("velocity", 0, duration_s=0.1), spec("velocity", 1, duration_s=0.1, noise_rad=1e200, seed=3)]
    good, bad = run_chunk(runs)
    assert bad["diverged"] and np.isnan(bad["max_tip_error_m"])
    assert not good["diverged"]
    assert_same(good, run_chunk(runs[:1])[0], rtol=1e-12)


def test_default_split_matches_serial_and_restores_switch_interval() -> None:
    """A chunk big enough to split by default gives the serial numbers; the GIL switch interval is restored."""
    runs = [spec("velocity", i, duration_s=0.03 + 0.001 * (i % 3), noise_rad=0.01, seed=i)
            for i in range(MIN_SPLIT_RUNS)]
    before = sys.getswitchinterval()
    split = run_chunk(runs, nthread=2)
    assert sys.getswitchinterval() == before
    serial = run_chunk(runs, nthread=2, split=False)
    for a, b in zip(split, serial):
        assert_same(a, b, rtol=1e-12)
        assert a["run_id"] == b["run_id"]


class _ReferenceCheck:
    """Sink: the reference each step got equals the reach evaluated at the batch's own clocks."""

    def __init__(self, task: ReachTask) -> None:
        self.task, self.steps = task, 0

    def __call__(self, record) -> None:
        want = self.task.reach(record.state.time_s)
        for got, w in zip((record.ref.x_m, record.ref.xd_m_s, record.ref.xdd_m_s2), want):
            np.testing.assert_array_equal(got, w)
        self.steps += 1


@pytest.mark.parametrize("durations", [(0.02, 0.03, 0.02), (0.03, 0.03, 0.03)])
def test_reference_table_is_the_trajectory(durations: tuple[float, ...]) -> None:
    """The per-step reference table holds exactly what HumanLikeReach gives at the batch's clock,
    for several reaches (a gather per step) and for one (a broadcast view of its rows)."""
    model = scaled_model(1.0)
    robot = controllers.Robot(model)
    task = ReachTask(timestep_s=model.opt.timestep, batch_size=3, duration_s=list(durations))
    assert task._table is not None
    check = _ReferenceCheck(task)
    Rollout(BatchStepper(model, 3, nthread=1, robot=robot), task, make_controller(spec("velocity"), robot),
            sinks=[check]).run()
    assert check.steps == int(task.n_steps.max()) + 1


# ---------------------------------------------------------------- a failing run stays in its row

#: The end point of the run that a patched controller refuses to reach.
POISON_M = (1.1, 0.7, 1.2)


@pytest.fixture
def poisoned(monkeypatch):
    """The velocity criterion raises ``exc`` whenever a member's reference is within 1 mm of POISON_M
    (only the run that reaches there gets so close), once that run is under way."""
    from arm4dof.controllers.velocity import VelocityController

    original = VelocityController.resolve

    def install(exc: BaseException) -> None:
        def resolve(self, state, ref):
            if np.any(np.linalg.norm(ref.x_m - np.array(POISON_M), axis=1) < 1e-3):
                raise exc
            return original(self, state, ref)

        monkeypatch.setattr(VelocityController, "resolve", resolve)

    return install


def _poison_runs(mcap: bool = False) -> list[RunSpec]:
    runs = [spec("velocity", i, duration_s=0.08 + 0.01 * i, noise_rad=0.01, seed=i, mcap=mcap) for i in range(6)]
    runs[3] = spec("velocity", 3, duration_s=0.05, end_m=POISON_M, mcap=mcap)
    return runs


@pytest.mark.parametrize("split", [False, True])
def test_a_run_that_raises_fails_alone_and_the_others_keep_their_numbers(poisoned, split) -> None:
    runs = _poison_runs()
    healthy = run_chunk(runs[:3] + runs[4:], split=False)  # before the patch: the truth
    poisoned(FloatingPointError("poisoned reach"))
    rows = run_chunk(runs, split=split)
    assert [r["run_id"] for r in rows] == [r.run_id for r in runs]
    bad = rows.pop(3)
    assert bad["status"] == "failed" and bad["error"] == "FloatingPointError: poisoned reach"
    assert all(bad[k] is None for k in METRIC_KEYS)
    for got, want in zip(rows, healthy):
        assert got["status"] == "ok" and got["error"] == ""
        assert {k: got[k] for k in METRIC_KEYS} == {k: want[k] for k in METRIC_KEYS}


def test_a_failed_run_keeps_its_log_up_to_the_failure(poisoned, tmp_path) -> None:
    """The failed run's MCAP file is closed properly (the official reader reads its summary) and
    holds the samples before the failure; a healthy run's log is complete."""
    from mcap.reader import make_reader

    poisoned(FloatingPointError("poisoned reach"))
    rows = run_chunk(_poison_runs(mcap=True), split=True, mcap_dir=str(tmp_path))

    def joint_times(path: str) -> list[int]:
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            assert reader.get_summary() is not None
            return [m.log_time for _, _, m in reader.iter_messages(topics=["/joint_states"])]

    bad, good = rows[3], rows[0]
    assert bad["status"] == "failed" and bad["mcap_file"] == str(tmp_path / "velocity-3.mcap")
    times = joint_times(bad["mcap_file"])
    assert 0 < len(times) < 51 and times[0] == 0  # stopped before its 51st sample at T = 0.05 s
    assert len(joint_times(good["mcap_file"])) == 81
    assert log_end(bad["mcap_file"])["outcome"] == "failed"
    assert log_end(bad["mcap_file"])["reason"] == "FloatingPointError: poisoned reach"
    assert log_end(good["mcap_file"])["outcome"] == "closed"


def log_end(path: str) -> dict[str, str]:
    """The ``arm4dof.end`` record of the MCAP log at ``path``."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        return next(m.metadata for m in make_reader(fh).iter_metadata() if m.name == "arm4dof.end")


def test_a_run_that_raises_in_a_full_batch_fails_alone(poisoned, tmp_path) -> None:
    """A chunk of more than BATCH_RUNS runs on one thread: the run that raises, in its second batch, fails alone,
    every other run (logged ones too, every message decoded) has the numbers of the chunk without the poison."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    n, bad = batch_runner.BATCH_RUNS + 2, batch_runner.BATCH_RUNS - 3
    runs = [spec("velocity", i, duration_s=0.02 + 0.01 * (i % 2), noise_rad=0.01, seed=i, mcap=i in (1, bad - 1, n - 1))
            for i in range(n)]
    runs[bad] = spec("velocity", bad, duration_s=0.03, end_m=POISON_M, mcap=True)
    healthy = run_chunk(runs, nthread=1, split=False)
    poisoned(FloatingPointError("poisoned reach"))
    rows = run_chunk(runs, nthread=1, split=False, mcap_dir=str(tmp_path))
    assert [r["status"] for r in rows] == ["failed" if i == bad else "ok" for i in range(n)]
    for i, (got, want) in enumerate(zip(rows, healthy)):
        assert i == bad or {k: got[k] for k in METRIC_KEYS} == {k: want[k] for k in METRIC_KEYS}, i
    for i in (1, bad - 1, bad, n - 1):
        with open(rows[i]["mcap_file"], "rb") as fh:
            assert sum(1 for _ in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()) > 0
        assert log_end(rows[i]["mcap_file"])["outcome"] == ("failed" if i == bad else "closed"), i


@pytest.mark.parametrize("split", [False, True])
def test_an_interrupt_is_not_a_failed_run(poisoned, split) -> None:
    poisoned(KeyboardInterrupt())
    before = sys.getswitchinterval()
    with pytest.raises(KeyboardInterrupt):
        run_chunk(_poison_runs(), split=split)
    assert sys.getswitchinterval() == before


def test_options_the_controller_refuses_fail_every_run_of_the_chunk() -> None:
    runs = [spec("velocity", i, w=(1e200,) * 4, seed=i) for i in range(3)]
    rows = run_chunk(runs)
    assert [r["status"] for r in rows] == ["failed"] * 3
    assert all("ControllerInputError: w = [1e+200" in r["error"] and "overflows" in r["error"] for r in rows)
    assert all(r["rms_tip_error_m"] is None and r["mcap_file"] is None for r in rows)


def test_diverged_run_says_so_in_status_and_error() -> None:
    runs = [spec("velocity", 0, duration_s=0.1), spec("velocity", 1, duration_s=0.1, noise_rad=1e200, seed=3)]
    good, bad = run_chunk(runs)
    assert (good["status"], good["error"]) == ("ok", "")
    assert bad["status"] == "diverged" and "diverged" in bad["error"]


#: The issue's singular reach: extended_jacobian passes det J_EXT ~ 0 near the end of this 5-s reach.
SINGULAR_END_M = (-2.3579, 0.5183, 0.0)


def test_singular_extended_jacobian_is_damped_in_a_batch_not_raised() -> None:
    """Each run at the singular end is flagged (damping > 0) on some steps and finishes ok; the
    regular run beside them gets the numbers of the single-run path, which still refuses the singular reach."""
    from arm4dof.controllers.errors import SingularJacobianError
    from arm4dof.envs.core import DataStepper

    runs = [spec("extended_jacobian", i, end_m=SINGULAR_END_M, duration_s=5.0, noise_rad=0.001, seed=i)
            for i in range(2)] + [spec("extended_jacobian", 2, duration_s=0.5)]
    model = scaled_model(1.0)
    robot = controllers.Robot(model)
    flagged = []
    task = ReachTask(timestep_s=model.opt.timestep, batch_size=3, end_m=[r.end_m for r in runs],
                     duration_s=[r.duration_s for r in runs])
    Rollout(BatchStepper(model, 3, nthread=1, robot=robot), task, make_controller(runs[0], robot),
            sinks=[lambda rec: flagged.append(rec.result.singular & (rec.step <= task.n_steps))]).run()
    assert np.any(flagged, axis=0).tolist() == [True, True, False]
    rows = run_chunk(runs)
    assert [r["status"] for r in rows] == ["ok"] * 3
    assert all(np.isfinite(r["rms_tip_error_m"]) for r in rows)
    single = run_reach("extended_jacobian", duration_s=0.5).summary
    assert {k: rows[2][k] for k in METRIC_KEYS} == {k: single[k] for k in METRIC_KEYS}
    one = ReachTask(timestep_s=model.opt.timestep, end_m=SINGULAR_END_M, duration_s=5.0)
    with pytest.raises(SingularJacobianError, match=r"det J_EXT"):
        Rollout(DataStepper(model, robot), one, controllers.make("extended_jacobian", robot)).run()


@pytest.mark.parametrize("n, size, split", [(1, 64, False), (1, 64, True), (2, 64, True), (7, 2, False), (7, 2, True),
                                            (512, 64, False), (512, 64, True), (100, 64, True), (3, 1, True)])
def test_pieces_cover_the_chunk_in_order_in_batches_of_at_most_size(n: int, size: int, split: bool) -> None:
    """Consecutive, in order, each at most ``size`` runs and within one run of the others; with ``split``
    driven two at a time and never one batch for two runs or more (a failed batch comes back smaller)."""
    groups = pieces(n, size, split)
    slices = [s for group in groups for s in group]
    assert [i for s in slices for i in range(n)[s]] == list(range(n))
    lengths = [s.stop - s.start for s in slices]
    assert max(lengths) <= max(size, 1) and max(lengths) - min(lengths) <= 1
    assert all(len(g) == (2 if split and n >= 2 else 1) for g in groups[:-1])
    if split and n >= 2:
        assert len(slices) >= 2


def test_a_chunk_in_small_batches_gives_the_rows_of_one_batch(monkeypatch) -> None:
    """Stepping a chunk as consecutive small batches, or as two overlapped halves, changes no run's numbers."""
    runs = [spec("energy", i, duration_s=0.04 + 0.01 * (i % 3), noise_rad=0.01, seed=i) for i in range(7)]
    whole = run_chunk(runs, nthread=1, split=False)
    monkeypatch.setattr(batch_runner, "BATCH_RUNS", 2)
    made: list[int] = []
    stepped: list[tuple[int, int]] = []  # (batch size, id of its stepper)

    def stepper(model, batch_size, **kw):
        made.append(batch_size)
        return BatchStepper(model, batch_size, **kw)

    def rollout(model, robot, part, recorders, on):
        stepped.append((len(part), id(on)))
        return make_rollout(model, robot, part, recorders, on)

    make_rollout = batch_runner._rollout
    monkeypatch.setattr(batch_runner, "BatchStepper", stepper)
    monkeypatch.setattr(batch_runner, "_rollout", rollout)
    for split in (False, True):
        made.clear(), stepped.clear()
        rows = run_chunk(runs, nthread=2, split=split)
        # overlapped: two halves; else batches of 2, the three of 2 on one stepper (reset by each rollout's start)
        assert [size for size, _ in stepped] == ([3, 4] if split else [1, 2, 2, 2]), stepped
        assert made == ([3, 4] if split else [1, 2]), made
        assert split or len({on for size, on in stepped if size == 2}) == 1
        assert [r["run_id"] for r in rows] == [r.run_id for r in runs]
        for got, want in zip(rows, whole):
            assert {k: got[k] for k in METRIC_KEYS} == {k: want[k] for k in METRIC_KEYS}
