"""Running campaigns: local processes and Ray give the same rows; kill -9 and resume loses and repeats nothing."""

from __future__ import annotations

import json

import contextlib
import hashlib
import importlib.util
import os
import signal
import subprocess
import sys
import threading
import time
import tomllib
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from arm4dof.envs.logs.log_summary import run_info
from arm4dof.experiments.campaign.backends import pool_context, usable_cpus
from arm4dof.experiments.campaign.batch_runner import run_chunk
from arm4dof.envs.logs.provenance import RECORD_KEYS, git_commit
from arm4dof.experiments.campaign.dataset import VECTORS, RunDataset
from arm4dof.experiments.campaign.driver import make_chunks, run_campaign
from arm4dof.experiments.campaign.progress import Progress
from arm4dof.experiments.campaign.runspec import METRIC_KEYS
from arm4dof.experiments.campaign.spec import CampaignError, load_spec, parse_spec
from arm4dof.experiments.cli import main

ROOT = Path(__file__).resolve().parents[1]

SMALL = """
[campaign]
name = "small"
chunk_runs = 2
mcap = 1
[sweep]
controller = ["velocity", "acceleration"]
duration_s = [0.1, 0.15]
noise_rad = 0.01
seed = [0, 1]
"""

# 16 one-run chunks of 0.15 s: long enough to be killed between two chunks.
KILLABLE = """
[campaign]
name = "killable"
chunk_runs = 1
[sweep]
controller = "velocity"
duration_s = 0.15
noise_rad = 0.01
seed = { count = 16 }
"""


def write_spec(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def rows_by_id(out: Path) -> dict[str, dict]:
    rows = RunDataset(out / "runs").read().to_pylist()
    counts = Counter(r["run_id"] for r in rows)
    assert max(counts.values()) == 1, f"duplicated runs: {[k for k, n in counts.items() if n > 1]}"
    return {r["run_id"]: r for r in rows}


def metrics(row: dict) -> tuple:
    """The row's metrics, each vector gathered from its columns ``<name>_1 .. <name>_n``."""
    values = [[row[f"{k}_{i}"] for i in range(1, VECTORS[k] + 1)] if k in VECTORS else row[k] for k in METRIC_KEYS]
    return tuple(np.round(np.ravel(v).astype(float), 9).tolist() for v in values)


@pytest.fixture(scope="module")
def small_local(tmp_path_factory) -> tuple[Path, Path]:
    """The small spec run once with two local worker processes."""
    tmp = tmp_path_factory.mktemp("local")
    path = write_spec(tmp, SMALL)
    assert main(["campaign", str(path), "--out", str(tmp / "out"), "--workers", "2", "--threads", "1"]) == 0
    return path, tmp / "out"


def test_local_campaign_writes_every_run_once_and_the_report(small_local) -> None:
    path, out = small_local
    spec = load_spec(path)
    rows = rows_by_id(out)
    assert set(rows) == {r.run_id for r in spec.runs} and len(rows) == 8
    assert len(RunDataset(out / "runs").parts()) == 4, "one part per chunk of 2"
    for run in spec.runs:
        row = rows[run.run_id]
        assert row["duration_s"] == run.duration_s and row["seed"] == run.seed and not row["diverged"]
        assert 0 < row["rms_tip_error_m"] <= row["max_tip_error_m"] < 10.0
        assert row["mcap"] == run.mcap and (row["mcap_file"] is not None) == run.mcap
        if run.mcap:  # the log, read back with the official reader, is this row's run
            assert row["mcap_file"] == f"mcap/{run.run_id}.mcap"  # relative to the directory holding runs/
            info = run_info(out / row["mcap_file"])
            samples = int(round(run.duration_s / 1e-3)) + 1  # t = 0 .. T
            assert info["counts"]["/joint_states"] == samples
            assert info["metadata"]["arm4dof"]["run_id"] == run.run_id
            assert json.loads(info["metadata"]["arm4dof"]["bump_m"]) == [0.0, 2.0, -1.0]  # eq 90's b, as followed
            assert info["metadata"]["arm4dof"]["start_rule"].endswith(f"(sigma_q = {run.noise_rad:g} rad, "
                                                                      "sigma_qd = 0 rad/s)")
            for key, value in info["metrics"].items():  # logged from the same batch: the same bits
                got = [row[f"{key}_{i}"] for i in range(1, len(value) + 1)] if isinstance(value, list) else row[key]
                assert got == value, key
    assert sum(r["mcap"] for r in rows.values()) == 2
    summary = (out / "summary.md").read_text()
    assert "8 runs" in summary and "| velocity | 4 |" in summary and "| acceleration | 4 |" in summary
    for png in ("error_vs_energy.png", "error_by_parameter.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "spec.toml").read_text() == SMALL


def test_campaign_dataset_groups_by_flat_columns_and_carries_provenance(small_local) -> None:
    path, out = small_local
    table = pq.read_table(out / "runs")  # the directory, as a pyarrow or pandas user reads it
    end = ["end_m_1", "end_m_2", "end_m_3"]
    grouped = table.group_by(end).aggregate([("rms_tip_error_m", "count")]).to_pydict()
    assert grouped["rms_tip_error_m_count"] == [8] and grouped["end_m_1"] == [1.2]
    counts = table.group_by(["controller", "gain_kx"]).aggregate([("run_id", "count")]).to_pydict()
    assert sorted(zip(counts["controller"], counts["gain_kx"], counts["run_id_count"]), key=str) == [
        ("acceleration", None, 4), ("velocity", 50.0, 4)]
    if importlib.util.find_spec("pandas"):  # pandas is optional: the same grouping through it
        assert table.to_pandas().groupby(end)["rms_tip_error_m"].count().tolist() == [8]
    rows = table.to_pylist()
    assert all(r["gain_kp"] == 900.0 and r["gain_kd"] == 60.0 for r in rows if r["controller"] == "acceleration")
    assert all(r["w_1"] is None and r["q_final_rad_4"] is not None for r in rows)
    record = RunDataset(out / "runs").provenance()
    assert record is not None and list(record)[:len(RECORD_KEYS)] == list(RECORD_KEYS)
    assert record["spec_name"] == "small" and record["git_commit"] == git_commit() and record["seed"] is None
    assert record["spec_sha256"] == hashlib.sha256(SMALL.encode()).hexdigest()
    assert record["per_run_columns"]["seed"] == ["seed"]
    assert "gain_kx" in record["per_run_columns"]["controller_options"]


def test_in_process_run_matches_the_worker_processes(small_local, tmp_path) -> None:
    path, out = small_local
    run_campaign(load_spec(path), out_dir=tmp_path / "serial", workers=0, nthread=1, bar=False)
    serial, parallel = rows_by_id(tmp_path / "serial"), rows_by_id(out)
    assert {k: metrics(r) for k, r in serial.items()} == {k: metrics(r) for k, r in parallel.items()}


@contextlib.contextmanager
def another_thread():
    """A second Python thread, alive (waiting) for the duration of the block."""
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        yield
    finally:
        stop.set()
        other.join()


def test_workers_fork_only_from_a_single_threaded_linux_process() -> None:
    progress = Progress("x", total=1, bar=False)  # the progress bar starts no monitor thread
    alone = threading.active_count() == 1
    expected = "fork" if sys.platform.startswith("linux") and alone else "spawn"
    assert pool_context().get_start_method() == expected
    progress.close("nowhere")
    with another_thread():
        assert pool_context().get_start_method() == "spawn"


def test_spawned_workers_give_the_same_rows(small_local, tmp_path) -> None:
    path, out = small_local
    with another_thread():  # a live thread: the workers are spawned, not forked
        assert pool_context().get_start_method() == "spawn"
        run_campaign(load_spec(path), out_dir=tmp_path / "spawned", workers=2, nthread=1, bar=False)
    got, want = rows_by_id(tmp_path / "spawned"), rows_by_id(out)
    assert {k: metrics(r) for k, r in got.items()} == {k: metrics(r) for k, r in want.items()}


def test_chunks_spread_a_small_campaign_over_the_workers() -> None:
    runs = list(parse_spec(tomllib.loads(KILLABLE)).runs)
    sizes = lambda **kw: sorted(len(c[1]) for c in make_chunks(runs, 512, **kw))  # noqa: E731
    assert sizes() == [16] and sizes(workers=2) == [8, 8] and sizes(workers=3) == [5, 5, 6]
    assert sizes(workers=64) == [1] * 16
    assert sorted(len(c[1]) for c in make_chunks(runs, 4, workers=2)) == [4, 4, 4, 4]
    ids = [r.run_id for c in make_chunks(runs, 512, workers=3) for r in c[1]]
    assert sorted(ids) == sorted(r.run_id for r in runs)


def test_ray_backend_gives_the_same_rows(small_local, tmp_path) -> None:
    ray = pytest.importorskip("ray")
    from arm4dof.experiments.campaign.backends import init_ray

    path, out = small_local
    init_ray(workers=2)
    try:
        for _ in range(2):  # the second campaign reuses the session the first one found
            result = run_campaign(load_spec(path), out_dir=tmp_path / f"ray{_}", backend="ray", bar=False)
            assert result.new == 8 and ray.is_initialized()
    finally:
        ray.shutdown()
    got, want = rows_by_id(tmp_path / "ray1"), rows_by_id(out)
    assert {k: metrics(r) for k, r in got.items()} == {k: metrics(r) for k, r in want.items()}


def test_existing_dataset_needs_resume_and_the_same_spec(small_local, tmp_path, capsys) -> None:
    path, out = small_local
    before = sorted(p.name for p in RunDataset(out / "runs").parts())
    assert main(["campaign", str(path), "--out", str(out)]) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert main(["campaign", str(path), "--out", str(out), "--resume", "--workers", "0"]) == 0
    assert "8/8 runs done (0 new" in capsys.readouterr().err
    other = write_spec(tmp_path, SMALL.replace("seed = [0, 1]", "seed = [5]"))
    assert main(["campaign", str(other), "--out", str(out), "--resume"]) == 2
    assert "belongs to another spec" in capsys.readouterr().err
    assert sorted(p.name for p in RunDataset(out / "runs").parts()) == before


def test_kill_and_resume_loses_and_repeats_nothing(tmp_path) -> None:
    path, out = write_spec(tmp_path, KILLABLE), tmp_path / "out"
    total = len(load_spec(path).runs)
    parts = RunDataset(out / "runs")
    cmd = [sys.executable, "-m", "experiments", "campaign", str(path), "--out", str(out), "--workers", "1",
           "--threads", "1"]
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not parts.parts() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its worker process
    finally:
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
    done_at_kill = len(parts.done_ids())
    assert 0 < done_at_kill < total, f"killed with {done_at_kill} of {total} runs done"
    (out / "runs" / ".part-deadbeef.parquet.0a1b2c3d.partial.parquet").write_bytes(b"PAR1 half a file")  # as a kill leaves
    assert main(["campaign", str(path), "--out", str(out), "--resume", "--workers", "0", "--threads", "1"]) == 0
    rows = rows_by_id(out)
    assert set(rows) == {r.run_id for r in load_spec(path).runs}
    assert not list((out / "runs").glob(".*.partial*"))
    assert len({r["chunk_id"] for r in rows.values()}) == total


def affinity_runner(runs, *, nthread, mcap_dir=None):
    """run_chunk, noting the CPUs this worker may run on in a file named by its pid."""
    cpus = " ".join(map(str, sorted(os.sched_getaffinity(0))))
    Path(os.environ["ARM4DOF_TEST_AFFINITY_DIR"], f"{os.getpid()}.txt").write_text(cpus)
    return run_chunk(runs, nthread=nthread)


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(usable_cpus()) < 2, reason="needs 2 CPUs")
def test_local_workers_are_pinned_one_per_cpu(tmp_path, monkeypatch) -> None:
    notes = tmp_path / "affinity"
    notes.mkdir()
    monkeypatch.setenv("ARM4DOF_TEST_AFFINITY_DIR", str(notes))
    spec = parse_spec(tomllib.loads(KILLABLE.replace("duration_s = 0.15", "duration_s = 0.01")))
    run_campaign(spec, out_dir=tmp_path / "out", workers=2, nthread=1, runner=f"{__name__}:affinity_runner",
                 bar=False)
    seen = {p.stem: p.read_text().split() for p in notes.glob("*.txt")}
    assert len(seen) == 2, f"expected both workers to step chunks, got {seen}"
    assert all(len(cpus) == 1 for cpus in seen.values()) and len({c[0] for c in seen.values()}) == 2
    assert {int(c[0]) for c in seen.values()} <= set(usable_cpus())
    assert os.sched_getaffinity(0) == set(usable_cpus())  # the parent itself is left free


#: Where this module's ``warm_up`` notes its calls (pid and run ids); set by the test that reads it.
WARM_NOTES = "ARM4DOF_TEST_WARM_FILE"


def warm_up(runs):
    """The runners of this module share this warm-up: note who called it, with which runs."""
    if WARM_NOTES in os.environ:
        with open(os.environ[WARM_NOTES], "a", encoding="utf-8") as f:
            f.write(f"{os.getpid()} {' '.join(r.run_id for r in runs)}\n")


def test_forking_parent_warms_up_once_before_the_workers(tmp_path, monkeypatch) -> None:
    """With fork, the parent calls the runner module's warm_up on one run per chunk, before any
    chunk runs; spawned workers would not inherit it, so it is skipped then."""
    notes = tmp_path / "warm.txt"
    monkeypatch.setenv(WARM_NOTES, str(notes))
    monkeypatch.setenv("ARM4DOF_TEST_AFFINITY_DIR", str(tmp_path))
    spec = parse_spec(tomllib.loads(KILLABLE.replace("duration_s = 0.15", "duration_s = 0.01")))
    chunks = make_chunks(list(spec.runs), spec.chunk_runs, workers=2)
    run_campaign(spec, out_dir=tmp_path / "out", workers=2, nthread=1, runner=f"{__name__}:affinity_runner",
                 bar=False)
    if pool_context().get_start_method() != "fork":
        assert not notes.exists()
        return
    (pid, *ids), = [line.split() for line in notes.read_text().splitlines()]
    assert int(pid) == os.getpid() and ids == [runs[0].run_id for _, runs in chunks]


def failing_runner(runs, *, nthread, mcap_dir=None):
    raise FloatingPointError("boom")


def short_runner(runs, *, nthread, mcap_dir=None):
    return []


@pytest.mark.parametrize("runner, message", [("failing_runner", "FloatingPointError: boom"),
                                             ("short_runner", "returned 0 rows for 2 runs")])
def test_a_failing_chunk_stops_with_its_name(small_local, tmp_path, runner, message) -> None:
    path, _ = small_local
    with pytest.raises(CampaignError, match="chunk .* failed") as info:
        run_campaign(load_spec(path), out_dir=tmp_path / "x", workers=0, runner=f"{__name__}:{runner}", bar=False)
    assert message in str(info.value)
    assert not RunDataset(tmp_path / "x" / "runs").parts()


# Two of the four chunks hold a w the criteria refuse (w w^T overflows): their runs fail.
PARTLY_BAD = """
[campaign]
name = "partly_bad"
[sweep]
controller = ["velocity", "acceleration"]
w = [[1e200, 1e200, 1e200, 1e200], [1.0, 1.0, 1.0, 1.0]]
duration_s = 0.05
seed = [0, 1]
"""


def test_failed_runs_are_rows_and_the_campaign_finishes(tmp_path, capsys) -> None:
    """In worker processes, the runs that raise become "failed" rows; every other run is done, the
    report lists the failed ones, the campaign exits 0 with the count, and --resume finishes at once."""
    path, out = write_spec(tmp_path, PARTLY_BAD), tmp_path / "out"
    assert main(["campaign", str(path), "--out", str(out), "--workers", "2", "--threads", "1"]) == 0
    assert "8 runs (8 new, 0 resumed, 4 failed)" in capsys.readouterr().out
    rows = rows_by_id(out)
    failed = {k for k, r in rows.items() if r["status"] == "failed"}
    assert len(rows) == 8 and failed == {k for k, r in rows.items() if r["w_1"] == 1e200}
    assert all("w w^T overflows" in rows[k]["error"] and rows[k]["rms_tip_error_m"] is None for k in failed)
    assert all(r["status"] == "ok" and r["error"] == "" and r["rms_tip_error_m"] > 0
               for k, r in rows.items() if k not in failed)
    summary = (out / "summary.md").read_text()
    assert "## Failed runs" in summary and all(f"| {rows[k]['controller']} | {k} | ControllerInputError: w = "
                                               in summary for k in failed)
    assert "| velocity | 4 | 2 | 0 |" in summary and "4 of 8 runs failed" in summary
    assert main(["campaign", str(path), "--out", str(out), "--resume", "--workers", "0"]) == 0
    assert "8 runs (0 new, 8 resumed, 4 failed)" in capsys.readouterr().out


def test_a_campaign_whose_every_run_fails_exits_1_after_its_report(tmp_path) -> None:
    bad = PARTLY_BAD.replace("[1e200, 1e200, 1e200, 1e200], [1.0, 1.0, 1.0, 1.0]", "[1e200, 1e200, 1e200, 1e200]")
    path, out = write_spec(tmp_path, bad), tmp_path / "out"
    cmd = [sys.executable, "-m", "experiments", "campaign", str(path), "--out", str(out), "--workers", "0"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert "every one of the 4 runs failed" in proc.stderr and "Traceback" not in proc.stderr
    assert "4 runs (4 new, 0 resumed, 4 failed)" in proc.stdout
    assert (out / "summary.md").read_text().count("| ControllerInputError: w = ") == 4


def test_the_singular_reach_of_issue_12_finishes(tmp_path) -> None:
    """extended_jacobian at the reach that makes J_EXT singular: damped in the batch, every run done."""
    spec = parse_spec(tomllib.loads("""
        [sweep]
        controller = ["extended_jacobian", "velocity"]
        end_m = [-2.3579, 0.5183, 0.0]
        duration_s = 5.0
        seed = { count = 2 }
        noise_rad = 0.001
    """))
    result = run_campaign(spec, out_dir=tmp_path / "out", workers=0, bar=False)
    assert (result.total, result.new, result.failed) == (4, 4, 0)
    assert [r["status"] for r in rows_by_id(tmp_path / "out").values()] == ["ok"] * 4


def test_a_finite_run_with_a_non_finite_metric_is_failed_not_ok(tmp_path, capsys):
    """kx = 1e308 overflows the command to inf while the state stays finite: the energy is NaN."""
    spec = tmp_path / "kx.toml"
    spec.write_text('[campaign]\nname = "kx"\n[sweep]\ncontroller = "velocity"\nduration_s = 0.01\n'
                    'seed = [0]\n[gains.velocity]\nkx = [1e308, 50.0]\n')
    assert main(["campaign", str(spec), "--out", str(tmp_path / "o"), "--workers", "0"]) == 0
    rows = {r["gain_kx"]: r for r in RunDataset(tmp_path / "o" / "runs").read().to_pylist()}
    assert rows[50.0]["status"] == "ok" and rows[50.0]["error"] == ""
    assert rows[1e308]["status"] == "failed" and "electrical_energy_j" in rows[1e308]["error"]
    assert "1 failed" in capsys.readouterr().out


def last_chunk_fails_runner(runs, *, nthread, mcap_dir=None):
    """run_chunk, except that the chunk of the campaign's last seed fails, after the others have finished."""
    if any(r.seed == 2 for r in runs):
        time.sleep(0.5)
        raise FloatingPointError("late failure")
    return run_chunk(runs, nthread=nthread)


def _without_report_process(monkeypatch) -> None:
    """Make the campaigns of a test write their report in this process, the plotting modules imported on a
    thread (as where this process cannot fork): the report process is forked only where the workers may be."""
    from multiprocessing import get_context

    from arm4dof.experiments.campaign import report_writer

    monkeypatch.setattr(report_writer, "pool_context", lambda: get_context("spawn"))
    monkeypatch.setattr(report_writer, "plotting_loaded", lambda: False)  # the import thread is started


def test_a_failed_campaign_leaves_no_thread_behind(tmp_path, monkeypatch) -> None:
    """The plotting modules' import thread, started once a worker had no chunk left, is over when the call
    returns, even by a failed chunk: a later campaign in this process may fork its workers again."""
    from arm4dof.experiments.campaign import report_writer

    _without_report_process(monkeypatch)
    started = []

    def slow_plotting():
        thread = threading.Thread(target=time.sleep, args=(1.0,), daemon=True)
        thread.start()
        started.append(thread)
        return thread

    monkeypatch.setattr(report_writer, "load_plotting", slow_plotting)
    spec = parse_spec(tomllib.loads(KILLABLE.replace("duration_s = 0.15", "duration_s = 0.01")
                                    .replace("count = 16", "count = 3")))
    with pytest.raises(CampaignError, match="late failure"):
        run_campaign(spec, out_dir=tmp_path / "out", workers=2, nthread=1, bar=False,
                     runner=f"{__name__}:last_chunk_fails_runner")
    assert len(started) == 1 and not started[0].is_alive()
    assert threading.active_count() == 1


class _SlowJoin:
    """A stand-in for the plotting import's thread whose join takes ``seconds``."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds

    def join(self) -> None:
        time.sleep(self.seconds)


def test_the_wait_for_the_plotting_import_counts_as_the_reports_time(tmp_path, monkeypatch) -> None:
    """run_wall_s ends when the last chunk is written: waiting for the plotting modules (the report's) is
    report_wall_s, so a campaign whose chunks end together is not charged for the import."""
    from arm4dof.experiments.campaign import report_writer

    _without_report_process(monkeypatch)
    monkeypatch.setattr(report_writer, "load_plotting", lambda: _SlowJoin(2.0))
    spec = parse_spec(tomllib.loads(KILLABLE.replace("duration_s = 0.15", "duration_s = 0.01")
                                    .replace("count = 16", "count = 3")))
    result = run_campaign(spec, out_dir=tmp_path / "out", workers=2, nthread=1, bar=False)
    assert result.new == 3 and result.report_wall_s >= 2.0


BUSY_CPU_S = 0.4  # CPU seconds each chunk of busy_runner spends before it steps


def busy_runner(runs, *, nthread, mcap_dir=None):
    """run_chunk after spinning BUSY_CPU_S of this worker's CPU time."""
    end = time.process_time() + BUSY_CPU_S
    while time.process_time() < end:
        pass
    return run_chunk(runs, nthread=nthread)


def test_run_cpu_s_counts_the_workers_cpu_time(tmp_path) -> None:
    """run_cpu_s holds the local workers' CPU time, not only this process's: three chunks that each spin
    BUSY_CPU_S in a worker make at least 3 BUSY_CPU_S, and the span it covers ends before the report."""
    spec = parse_spec(tomllib.loads(KILLABLE.replace("duration_s = 0.15", "duration_s = 0.01")
                                    .replace("count = 16", "count = 3")))
    own = time.process_time()
    result = run_campaign(spec, out_dir=tmp_path / "out", workers=2, nthread=1, bar=False,
                          runner=f"{__name__}:busy_runner")
    assert result.new == 3
    assert result.run_cpu_s >= 3 * BUSY_CPU_S
    assert time.process_time() - own < 3 * BUSY_CPU_S  # the spinning was not this process's


def test_the_report_reads_vectors_as_wide_as_the_rows_columns() -> None:
    """A 7-joint model's rows carry w_1 .. w_7: synergy weights that differ only in w_7 are a swept parameter,
    and the peak voltage of the table is the largest of all seven motors."""
    from arm4dof.experiments.campaign import report, report_rows

    base = {"controller": "velocity", "weights": None, "duration_s": 1.0, "motor_scale": 1.0, "noise_rad": 0.0,
            "seed": 0, "start_m_1": 0.0, "start_m_2": 1.0, "start_m_3": 0.0, "end_m_1": 1.0, "end_m_2": 0.0,
            "end_m_3": 0.0, **{f"w_{i}": 1.0 for i in range(1, 8)}}
    rows = [dict(base), {**base, "w_7": 2.0}]
    assert report.swept_parameters(rows) == {"w": 2}
    assert report_rows.vector(rows[1], "w") == (1.0,) * 6 + (2.0,)


def test_more_workers_than_memory_holds_are_refused_before_anything_is_written(tmp_path) -> None:
    """--workers 100000 would fork 100000 processes of about 0.3 GB each: refused, naming the limit, and no
    output directory is made."""
    from arm4dof.errors import UsageError

    spec = parse_spec(tomllib.loads(KILLABLE.replace("count = 16", "count = 1000")))
    with pytest.raises(UsageError, match=r"--workers 100000 is more than this machine holds: 1000 processes.*"
                                         r"at most \d+ workers"):
        run_campaign(spec, out_dir=tmp_path / "out", workers=100_000, nthread=1, bar=False)
    assert not (tmp_path / "out").exists()


def test_the_worker_bound_counts_the_processes_that_start_and_lowers_the_default(tmp_path, monkeypatch) -> None:
    """--workers 100000 on 3 runs starts at most 3 processes: accepted. On a machine with more CPUs than its memory
    holds workers for, the default is lowered to what it holds instead of refused as a flag never given."""
    from arm4dof.experiments.campaign import driver, spec_limits

    spec = parse_spec(tomllib.loads(KILLABLE.replace("count = 16", "count = 3")))
    assert driver.local_workers(100_000, spec) == 100_000
    monkeypatch.setattr(driver, "default_workers", lambda: 128)
    need, _ = spec_limits.estimate_memory(spec.runs, spec.chunk_runs, spec.timestep_s)
    monkeypatch.setattr(spec_limits, "memory_budget_bytes", lambda: 4 * need)
    assert driver.local_workers(None, spec) == 4


def test_the_pool_has_no_more_processes_than_chunks(tmp_path, monkeypatch) -> None:
    """Workers beyond the chunks would only idle (a forked pool starts them all at once): 3 runs in 3 chunks with
    --workers 8 start 3 processes."""
    from arm4dof.experiments.campaign import backends

    sizes = []
    real = backends.ProcessPoolExecutor

    def pool(*args, max_workers, **kwargs):
        sizes.append(max_workers)
        return real(*args, max_workers=max_workers, **kwargs)

    monkeypatch.setattr(backends, "ProcessPoolExecutor", pool)
    spec = parse_spec(tomllib.loads(KILLABLE.replace("duration_s = 0.15", "duration_s = 0.01")
                                    .replace("count = 16", "count = 3")))
    result = run_campaign(spec, out_dir=tmp_path / "out", workers=8, nthread=1, bar=False)
    assert result.new == 3 and sizes == [3]


def test_the_summary_names_the_site_the_runs_tracked(tmp_path) -> None:
    """A spec that names no site tracks the model's default (H, else its only site): on the Panda that is
    ``flange``, which summary.md named 'site H' while the runs and their logs used flange."""
    from arm4dof.experiments.cli import main

    panda = Path(__file__).resolve().parents[1] / "assets" / "panda.xml"
    spec = tmp_path / "p.toml"
    spec.write_text(f"[campaign]\nname = 'p'\nmodel = '{panda}'\n[sweep]\ncontroller = 'velocity'\nduration_s = 0.01\n")
    assert main(["campaign", str(spec), "--out", str(tmp_path / "o"), "--workers", "0"]) == 0
    model_line = next(x for x in (tmp_path / "o" / "summary.md").read_text().splitlines() if x.startswith("Model:"))
    assert "; site flange;" in model_line and "site H" not in model_line, model_line
