"""The campaign dataset: flat scalar columns, gain columns, relative mcap_file, provenance, and the report."""

from __future__ import annotations

import importlib.util
import os

import pyarrow.parquet as pq
import pytest

from arm4dof.envs.core import START_RULE
from arm4dof.envs.logs.provenance import RECORD_KEYS, from_parquet_metadata, mcap_metadata
from arm4dof.errors import CampaignError
from arm4dof.experiments.campaign.dataset import (GAIN_OPTIONS, SCHEMA, VECTORS, RunDataset, campaign_provenance,
                                                  flatten_row)
from arm4dof.experiments.campaign.report import write_report
from arm4dof.experiments.campaign.runspec import RunSpec

ENDS = ((1.2, 0.6, 1.1), (1.1, 0.5, 1.0))


def _metrics(k: int) -> dict:
    """Metrics of run k, in a runner's form (vectors as lists)."""
    return {"max_tip_error_m": 2e-3 * (k + 1), "rms_tip_error_m": 1e-3 * (k + 1), "q_final_rad": [0.1 * k] * 4,
            "peak_torque_nm": [1.0, 2.0, 3.0, 4.0], "peak_voltage_v": [5.0, 6.0, 7.0, 8.0 + k],
            "peak_current_a": [0.5, 0.25 * k, 1.0, 2.0], "electrical_energy_j": 10.0 - k, "saturated_steps": 0,
            "diverged": False}


def _runs() -> list[RunSpec]:
    """Velocity runs with kx swept, acceleration runs with w given: two end points each."""
    runs = [RunSpec(run_id=f"v{i}", controller="velocity", gains={"kx": kx}, end_m=end)
            for i, (kx, end) in enumerate((kx, e) for kx in (25.0, 50.0) for e in ENDS)]
    runs += [RunSpec(run_id=f"a{i}", controller="acceleration", w=(1.0, 2.0, 3.0, 4.0), end_m=e, seed=i)
             for i, e in enumerate(ENDS)]
    return runs


@pytest.fixture
def out(tmp_path):
    """A campaign directory with two parts; one run's log given absolute, one relative to the cwd."""
    out = tmp_path / "out"
    data = RunDataset(out / "runs")
    record = campaign_provenance("unit", "[campaign]\nname = 'unit'\n")
    rows = [{**r.row(), **_metrics(k), "mcap_file": None} for k, r in enumerate(_runs())]
    rows[0]["mcap_file"] = str(out / "mcap" / "v0.mcap")
    rows[4]["mcap_file"] = os.path.relpath(out / "mcap" / "a0.mcap")
    data.write_chunk("c1", rows[:4], provenance=record)
    data.write_chunk("c2", rows[4:], provenance=record)
    return out


def test_every_column_is_a_scalar_named_per_component(out) -> None:
    table = pq.read_table(out / "runs")
    assert table.schema.remove_metadata() == SCHEMA and table.num_rows == 6
    for name, n in VECTORS.items():
        assert name not in table.column_names and [f"{name}_{i}" for i in range(1, n + 1)] == [
            c for c in table.column_names if c.rsplit("_", 1)[0] == name]
    assert {"q_final_rad_4", "peak_torque_nm_1", "peak_voltage_v_4", "peak_current_a_1", "start_m_3"} <= set(
        table.column_names)
    assert all(not str(t).startswith("list") for t in table.schema.types)


def test_round_trip_of_vectors_gains_and_logs(out) -> None:
    rows = {r["run_id"]: r for r in RunDataset(out / "runs").read().to_pylist()}
    v0, a1 = rows["v0"], rows["a1"]
    assert [v0[f"end_m_{i}"] for i in (1, 2, 3)] == list(ENDS[0]) and v0["peak_voltage_v_4"] == 8.0
    assert [a1[f"w_{i}"] for i in range(1, 5)] == [1.0, 2.0, 3.0, 4.0] and v0["w_1"] is None
    assert v0["gain_kx"] == 25.0 and rows["v2"]["gain_kx"] == 50.0 and v0["gain_kv"] == 60.0
    assert v0["gain_kp"] is None and a1["gain_kp"] == 900.0 and a1["gain_kx"] is None
    assert {f"gain_{g}" for g in ("kx", "kv", "kp", "kd", "null_damping", "regularisation")} <= set(v0)
    assert [a1[f"peak_current_a_{i}"] for i in range(1, 5)] == [0.5, 1.25, 1.0, 2.0]
    assert v0["mcap_file"] == "mcap/v0.mcap" and rows["a0"]["mcap_file"] == "mcap/a0.mcap"
    assert rows["v1"]["mcap_file"] is None


def test_rows_group_by_end_point(out) -> None:
    table = pq.read_table(out / "runs")
    end = ["end_m_1", "end_m_2", "end_m_3"]
    grouped = table.group_by(end).aggregate([("rms_tip_error_m", "count")]).to_pydict()
    assert sorted(zip(grouped["end_m_1"], grouped["rms_tip_error_m_count"])) == [(1.1, 3), (1.2, 3)]
    if importlib.util.find_spec("pandas"):
        assert table.to_pandas().groupby(end)["rms_tip_error_m"].count().tolist() == [3, 3]


def test_schema_metadata_is_the_campaign_record(out) -> None:
    for part in RunDataset(out / "runs").parts():
        record = from_parquet_metadata(pq.read_schema(part).metadata)
        assert list(record)[:len(RECORD_KEYS)] == list(RECORD_KEYS)
        assert list(mcap_metadata(record)) == list(record)
        assert record["controller"] is None and record["seed"] is None and record["spec_name"] == "unit"
        assert len(record["spec_sha256"]) == 64 and record["start_rule"] == START_RULE
        assert record["per_run_columns"]["controller_options"][-len(GAIN_OPTIONS):] == [
            f"gain_{g}" for g in GAIN_OPTIONS]
    assert RunDataset(out / "runs").read().schema.metadata == pq.read_schema(
        RunDataset(out / "runs").parts()[0]).metadata


@pytest.mark.parametrize("change, message", [
    (lambda r: r.pop("diverged"), "returned no 'diverged'"),
    (lambda r: r.pop("peak_current_a"), "returned no 'peak_current_a'"),
    (lambda r: r.update(q_final_rad=[0.0] * 3), "q_final_rad has 3 components"),
    (lambda r: r.update(gains={"kp": 1.0}), "no numeric option 'kp'"),
])
def test_a_row_breaking_the_contract_is_refused(change, message) -> None:
    row = {**_runs()[0].row(), **_metrics(0)}
    change(row)
    with pytest.raises(CampaignError, match=message):
        flatten_row(row)


def test_report_reads_the_flat_columns(out) -> None:
    files = write_report(RunDataset(out / "runs").read(), out, name="unit")
    text = (out / "summary.md").read_text()
    assert [f.name for f in files] == ["summary.md", "error_vs_energy.png", "error_by_parameter.png"]
    assert "velocity.kx (2 values)" in text and "end_m (2 values)" in text
    assert "| velocity | 4 | 0 |" in text and "| acceleration | 2 | 0 |" in text
    assert "| velocity | v0 | 1 | 10 |" in text and "kx=25 |" in text  # best velocity run and its swept gain
    # medians: velocity rms 2.5 mm, energy 8.5 J; acceleration rms 5.5 mm, energy 5.5 J
    assert ("The median RMS tip error is lowest for `velocity` (2.5 mm) and highest for `acceleration` (5.5 mm); the "
            "median electrical energy is lowest for `acceleration` (5.5 J) and highest for `velocity` (8.5 J).") in text
    assert "All 6 runs ended with a finite error." in text and "2 logged" in text
