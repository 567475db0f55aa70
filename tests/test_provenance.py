"""The provenance record: one set of keys in its MCAP, Parquet and summary.json forms; git commit; motors."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from arm4dof.assets import load_model
from arm4dof.envs.logs.provenance import (RECORD_KEYS, from_parquet_metadata, git_commit, mcap_metadata,
                                          model_sha256, motor_data, parquet_metadata, provenance)
from arm4dof.version import __version__

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def record(model) -> dict:
    options = {"kx": 50.0, "kv": np.float64(60.0), "w": np.array([1.0, 2.0, 3.0, 4.0]), "weights": "model"}
    return provenance(model, controller="velocity", options=options, start_rule="q(0) = qpos0", seed=7,
                      run_id="r1", duration_s=1.0)


def test_record_has_the_keys_then_the_extras(record, model) -> None:
    assert list(record) == [*RECORD_KEYS, "run_id", "duration_s"]
    assert record["package_version"] == __version__ and record["model_sha256"] == model_sha256(model)
    assert record["controller_options"] == {"kx": 50.0, "kv": 60.0, "w": [1.0, 2.0, 3.0, 4.0], "weights": "model"}
    assert record["seed"] == 7 and record["timestep_s"] == model.opt.timestep
    json.dumps(record, allow_nan=False)  # JSON-able as it is: summary.json stores it so


def test_the_three_forms_have_the_same_keys(record, tmp_path) -> None:
    mcap = mcap_metadata(record)
    parquet = from_parquet_metadata(parquet_metadata(record))
    path = tmp_path / "summary.json"
    path.write_text(json.dumps({"provenance": record}))
    summary = json.loads(path.read_text())["provenance"]
    assert list(mcap) == list(parquet) == list(summary) == list(record)
    assert all(isinstance(v, str) for v in mcap.values())
    assert {k: json.loads(v) if not isinstance(record[k], str) else v for k, v in mcap.items()} == record
    assert parquet == summary == record


def test_extras_cannot_shadow_record_keys(model) -> None:
    with pytest.raises(TypeError, match="motors"):
        provenance(model, controller="x", options={}, start_rule=None, seed=None, motors=[])


def test_git_commit_is_head_of_this_checkout_and_none_elsewhere(tmp_path) -> None:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout with git available")
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip(f"git refuses this checkout: {head.stderr.strip()}")
    assert git_commit() == git_commit(ROOT) == head.stdout.strip()
    copy = tmp_path / "copy"
    shutil.copytree(ROOT / "envs" / "logs", copy / "envs" / "logs")  # a source copy without .git
    assert git_commit(copy) is None and git_commit(tmp_path / "missing") is None
    assert git_commit(ROOT / "envs") is None, "a subdirectory is not the source tree's checkout"


def test_joint_torque_limit_is_gear_times_motor_limit(model) -> None:
    motors = motor_data(model)
    assert len(motors) == model.nu == 4
    for a, m in enumerate(motors):
        gear, k = model.actuator_gear[a, 0], model.actuator_gainprm[a, 1]
        i_max = model.actuator_forcerange[a, 1] / k
        assert gear == 156.0 and i_max == pytest.approx(5.0, abs=1e-12)
        assert abs(m["joint_torque_limit_nm"] - gear * k * 5.0) < 1e-9
        assert m["joint_torque_limit_nm"] == pytest.approx(156 * 0.06035 * 5, rel=1e-5)  # 47.07 N m
        assert abs(m["motor_torque_limit_nm"] - k * 5.0) < 1e-12


def test_summary_json_holds_each_runs_record(tmp_path) -> None:
    from arm4dof.experiments.paper import PAPER_CONTROLLERS, run_paper
    from arm4dof.experiments.paper_outputs import write_summary

    write_summary(tmp_path, run_paper(horizon_s=0.003, image_hz=0.0), weights="paper")
    summary = json.loads((tmp_path / "summary.json").read_text())
    for name in PAPER_CONTROLLERS:
        rec = summary["controllers"][name]["provenance"]
        assert list(rec)[:len(RECORD_KEYS)] == list(RECORD_KEYS) and list(mcap_metadata(rec)) == list(rec)
        assert rec["controller"] == name and rec["controller_options"]["name"] == name
        assert rec["motors"][0]["joint_torque_limit_nm"] == pytest.approx(47.073, abs=1e-3)
    options = {n: summary["controllers"][n]["provenance"]["controller_options"] for n in PAPER_CONTROLLERS}
    assert options["velocity"]["kx"] == 50.0 and options["energy"]["kp"] == 900.0  # the controllers' defaults


def test_summary_json_gives_the_runs_horizon_as_their_records_do(tmp_path) -> None:
    """run.horizon_s and paper_check's time_s were the last sample's summed clock (0.010000000000000002 s after
    ten steps of 1 ms), each run's record K h = 0.01 s: one horizon, written two ways."""
    from arm4dof.experiments.paper import run_paper, paper_check
    from arm4dof.experiments.paper_outputs import write_summary

    runs = run_paper(horizon_s=0.01, image_hz=0.0)
    check = paper_check(runs, weights="model", start="consistent", other_q_final_rad=[0.0] * 4)
    summary = write_summary(tmp_path, runs, weights="model", check=check)
    horizons = {r.run.provenance["horizon_s"] for r in runs}
    assert horizons == {0.01} and summary["run"]["horizon_s"] == 0.01
    assert {c["time_s"] for c in summary["paper_check"].values()} == {0.01}
