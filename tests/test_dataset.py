"""The campaign dataset: flat scalar columns, gain columns, relative mcap_file, provenance, the report,
and one row per run whatever parts exist."""

from __future__ import annotations

import importlib.util
import os
import shutil
import tomllib

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from arm4dof.assets import load_model
from arm4dof.envs.core import START_RULE
from arm4dof.envs.logs.provenance import RECORD_KEYS, from_parquet_metadata, mcap_metadata
from arm4dof.errors import CampaignError
from arm4dof.experiments.campaign.dataset import (GAIN_OPTIONS, SCHEMA, VECTORS, VOLATILE, RunDataset,
                                                  campaign_provenance, flatten_row, one_row_per_run)
from arm4dof.experiments.campaign.driver import run_campaign
from arm4dof.experiments.campaign.report import write_report
from arm4dof.experiments.campaign.runspec import RunSpec
from arm4dof.experiments.campaign.spec import parse_spec
from arm4dof.experiments.cli import main

from campaign_helpers import TINY
from conftest import MODELS_DIR

ENDS = ((1.2, 0.6, 1.1), (1.1, 0.5, 1.0))


def _metrics(k: int) -> dict:
    """Metrics of run k, in a runner's form (vectors as lists)."""
    return {"max_tip_error_m": 2e-3 * (k + 1), "rms_tip_error_m": 1e-3 * (k + 1), "q_final_rad": [0.1 * k] * 4,
            "peak_torque_nm": [1.0, 2.0, 3.0, 4.0], "peak_voltage_v": [5.0, 6.0, 7.0, 8.0 + k],
            "peak_current_a": [0.5, 0.25 * k, 1.0, 2.0], "electrical_energy_j": 10.0 - k, "saturated_steps": 0,
            "diverged": False,
            "energy_balance": {"electrical_j": 10.0 - k, "kinetic_j": -2.0, "potential_j": 1.0, "copper_loss_j": 9.0 - k,
                               "friction_loss_j": 2.0, "inductive_j": 0.0, "residual_j": 0.0}}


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


def test_a_chunk_takes_numpy_values_and_refuses_rows_of_two_arms(tmp_path) -> None:
    """A runner's numpy vectors and scalars are stored as the numbers they hold; one part is one arm."""
    row = {**_runs()[0].row(), **_metrics(1), "mcap_file": None}
    row.update(q_final_rad=np.array([0.5, -0.25, 1.0, 2.0]), saturated_steps=np.int64(7), diverged=np.bool_(False))
    data = RunDataset(tmp_path / "runs")
    (stored,) = pq.read_table(data.write_chunk("np", [row])).to_pylist()
    assert [stored[f"q_final_rad_{i}"] for i in range(1, 5)] == [0.5, -0.25, 1.0, 2.0]
    assert stored["saturated_steps"] == 7 and stored["diverged"] is False
    other = {**row, "model_file": str(MODELS_DIR / "arm7.xml"), "q_final_rad": [0.0] * 7}
    with pytest.raises(CampaignError, match="different numbers of joints"):
        data.write_chunk("two", [row, other])


def test_parts_written_here_are_read_from_memory_as_the_files_hold_them(out) -> None:
    """read() of the object that wrote the parts equals a read of the files by a fresh one, schema metadata
    included; once a part's file is replaced by other rows, the new file is read, not the memory."""
    data = RunDataset(out / "runs")
    record = campaign_provenance("unit", "[campaign]\nname = 'unit'\n")
    rows = [{**r.row(), **_metrics(k), "mcap_file": None} for k, r in enumerate(_runs())]
    data.write_chunk("c1", rows[:4], provenance=record)
    data.write_chunk("c2", rows[4:], provenance=record)
    assert data.read().equals(RunDataset(out / "runs").read(), check_metadata=True)
    assert data._table(data.parts()[0], SCHEMA) is data._written["part-c1.parquet"][1]
    RunDataset(out / "runs").write_chunk("c2", [{**rows[4], "rms_tip_error_m": 1.0}], provenance=record)
    table = data.read()
    assert table.equals(RunDataset(out / "runs").read(), check_metadata=True) and table.num_rows == 5
    assert 1.0 in table.column("rms_tip_error_m").to_pylist()


def test_report_reads_the_flat_columns(out) -> None:
    files = write_report(RunDataset(out / "runs").read(), out, name="unit")
    text = (out / "summary.md").read_text()
    assert [f.name for f in files] == ["summary.md", "error_vs_energy.png", "error_by_parameter.png"]
    assert "velocity.kx (2 values)" in text and "end_m (2 values)" in text
    assert "| velocity | 4 | 0 |" in text and "| acceleration | 2 | 0 |" in text
    assert "| velocity | v0 | 1 | 11 |" in text and "kx=25 |" in text  # best velocity run (losses 11 J), swept gain
    # and its end point, swept too; the seeds (0 and 1) are swept; acceleration's w is set (not swept, not ones)
    assert "| kx=25 | end_m=(1.2, 0.6, 1.1), seed=0 |" in text
    assert "| defaults | w=(1, 2, 3, 4), end_m=(1.2, 0.6, 1.1), seed=0 |" in text
    # medians: velocity rms 2.5 mm, losses 9.5 J; acceleration rms 5.5 mm, losses 6.5 J (copper 9 - k + friction 2)
    assert ("The median RMS tip error is lowest for `velocity` (2.5 mm) and highest for `acceleration` (5.5 mm); the "
            "median energy lost (copper + friction) is lowest for `acceleration` (6.5 J) and highest for `velocity` "
            "(9.5 J).") in text
    assert "All 6 runs ended with a finite error." in text and "2 logged" in text


def test_the_report_says_where_its_medians_are_not_like_for_like(out, tmp_path) -> None:
    """The findings name, from the rows, series that pool more option settings than others, series that ran
    different tasks, and the runs whose drives saturated (their losses leave out the current limit's share)."""
    write_report(RunDataset(out / "runs").read(), out, name="unit")
    text = (out / "summary.md").read_text()
    # velocity sweeps kx over 2 values, acceleration has one w; both ran the same two ends (a1's seed draws no noise)
    assert "pool different numbers of controller option settings (gains, w): `velocity` 2, `acceleration` 1." in text
    assert "different tasks" not in text and "saturated" not in text
    data, record = RunDataset(tmp_path / "b" / "runs"), campaign_provenance("unit", "[campaign]\nname = 'unit'\n")
    runs = [RunSpec(run_id=f"v{i}", controller="velocity", end_m=e) for i, e in enumerate(ENDS)]
    runs += [RunSpec(run_id="e0", controller="energy", end_m=ENDS[0], gains={"kp": 100.0})]  # set, not swept
    rows = [{**r.row(), **_metrics(k), "mcap_file": None} for k, r in enumerate(runs)]
    rows[2]["saturated_steps"] = 7
    data.write_chunk("c1", rows, provenance=record)
    write_report(data.read(), tmp_path / "b", name="unit")
    text = (tmp_path / "b" / "summary.md").read_text()
    assert "Not like for like: the series ran different tasks (reach, motor scale, start noise and its seed): " \
           "`velocity` 2, `energy` 1, 1 common to all." in text
    assert "option settings" not in text
    assert "| energy | e0 |" in text and "| kp=100 | end_m=(1.2, 0.6, 1.1) |" in text  # a gain set is no default
    assert "| velocity | v0 |" in text and "| defaults | end_m=(1.2, 0.6, 1.1) |" in text
    assert "Runs whose drives saturated, whose losses leave out what a current-limited drive dissipates (their " \
           "residual holds it): `energy` 1 of 1." in text


def test_the_findings_do_not_rank_series_whose_medians_are_equal(tmp_path) -> None:
    """Two series with the same median losses (as printed) are not 'lowest' and 'highest': a campaign whose
    criteria drew the same energy said 'lowest for `acceleration` (2.119 J) and highest for `velocity` (2.119 J)'."""
    data, record = RunDataset(tmp_path / "runs"), campaign_provenance("unit", "[campaign]\nname = 'unit'\n")
    runs = [RunSpec(run_id="v0", controller="velocity"), RunSpec(run_id="a0", controller="acceleration")]
    rows = [{**r.row(), **_metrics(k), "mcap_file": None} for k, r in enumerate(runs)]
    for row in rows:
        row["energy_balance"] = {**row["energy_balance"], "copper_loss_j": 4.0}
    data.write_chunk("c1", rows, provenance=record)
    write_report(data.read(), tmp_path, name="unit")
    text = (tmp_path / "summary.md").read_text()
    assert "The median RMS tip error is lowest for `velocity` (1 mm) and highest for `acceleration` (2 mm)" in text
    assert "the median energy lost (copper + friction) is the same for every series (6 J)" in text
    assert "highest for `acceleration` (6 J)" not in text and "highest for `velocity` (6 J)" not in text


def test_the_dataset_has_one_row_per_run_whatever_parts_exist(tmp_path) -> None:
    """Parts of two chunkings of one spec (as two campaigns at once left them) read as one row per run."""
    spec = parse_spec(tomllib.loads(TINY))
    run_campaign(spec, out_dir=tmp_path / "a", workers=0, bar=False)  # one chunk of 16
    run_campaign(spec, out_dir=tmp_path / "b", workers=2, nthread=1, bar=False)  # two chunks of 8
    for part in RunDataset(tmp_path / "b" / "runs").parts():
        shutil.copy(part, tmp_path / "a" / "runs")
    assert pq.read_table(tmp_path / "a" / "runs").num_rows == 32  # what a plain reader sees
    rows = RunDataset(tmp_path / "a" / "runs").read()
    assert rows.num_rows == 16 and sorted(rows.column("run_id").to_pylist()) == sorted(r.run_id for r in spec.runs)
    (tmp_path / "tiny.toml").write_text(TINY)
    assert main(["campaign", str(tmp_path / "tiny.toml"), "--out", str(tmp_path / "a"), "--resume",
                 "--workers", "0"]) == 0
    assert "16 runs" in (tmp_path / "a" / "summary.md").read_text()


def test_differing_rows_of_one_run_are_an_error_naming_them(tmp_path) -> None:
    spec = parse_spec(tomllib.loads(TINY))
    run_campaign(spec, out_dir=tmp_path, workers=0, bar=False)
    data = RunDataset(tmp_path / "runs")
    (part,) = data.parts()
    table = pq.read_table(part)
    energy = table.column("electrical_energy_j").to_pylist()
    energy[3] *= 1 + 1e-12
    changed = table.set_column(table.schema.get_field_index("electrical_energy_j"), "electrical_energy_j",
                               pa.array(energy))
    pq.write_table(changed.slice(2, 3), tmp_path / "runs" / "part-zcopy.parquet")
    with pytest.raises(CampaignError, match=f"two different rows for run {table['run_id'][3]} "
                                            rf"\({part.name} and part-zcopy.parquet\).*electrical_energy_j"):
        data.read()
    with pytest.raises(CampaignError, match="two different rows"):
        data.done_ids()


def test_rows_of_one_run_merge_when_only_the_chunk_differs(out) -> None:
    """A run in two parts is one row, the first part's; a column unknown here is compared like the others."""
    data = RunDataset(out / "runs")
    again = pq.read_table(data.parts()[0]).slice(0, 2)
    again = again.set_column(again.schema.get_field_index("chunk_id"), "chunk_id", pa.array(["c3", "c3"]))
    pq.write_table(again, out / "runs" / "part-c3.parquet")
    rows = data.read()
    assert rows.num_rows == 6 and rows.column("run_id").to_pylist() == [r.run_id for r in _runs()]
    assert rows.column("chunk_id").to_pylist()[:2] == [None, None]  # kept from part-c1, written without one
    table = pa.table({"run_id": ["x", "y", "x"], "status": ["ok", "ok", "failed"], VOLATILE[1]: [1.0, 2.0, 3.0]})
    with pytest.raises(CampaignError, match=r"run x \(p1 and p3\): they differ in status"):
        one_row_per_run(table, ["p1", "p2", "p3"])
    same = table.set_column(1, "status", pa.array(["ok", "ok", "ok"]))
    assert one_row_per_run(same).column(VOLATILE[1]).to_pylist() == [1.0, 2.0]
    nan = pa.table({"run_id": ["x", "x"], "v": [float("nan"), float("nan")]})
    assert one_row_per_run(nan).num_rows == 1


def test_every_row_names_every_option_of_its_controller(tmp_path) -> None:
    """String options (solver, difference, on_singular) and the resolved W were in no column."""
    import json

    from arm4dof import controllers as ctl
    from arm4dof.experiments.campaign.batch_runner import run_chunk

    runs = [RunSpec(run_id=f"{n}", controller=n, duration_s=0.01) for n in ("geometric", "energy", "extended_jacobian",
                                                                          "velocity")]
    data = RunDataset(tmp_path / "runs")
    for run in runs:
        data.write_chunk(run.run_id, run_chunk([run], nthread=1))
    rows = {r["run_id"]: json.loads(r["controller_options"]) for r in data.read().to_pylist()}
    assert rows["geometric"]["difference"] == "central" and rows["energy"]["solver"] == "exact"
    assert rows["extended_jacobian"]["on_singular"] == "damp"  # what a campaign's batches use
    robot = ctl.Robot(load_model())
    np.testing.assert_array_equal(rows["velocity"]["W"], ctl.make("velocity", robot).weight)  # S resolved, not a name
    assert rows["energy"]["regularisation"] == 0.0


def test_the_parts_kept_in_memory_stay_within_their_bound(out, monkeypatch) -> None:
    """Past KEEP_WRITTEN_BYTES the parts are not kept (the campaign's process does not grow with a million-run
    campaign): they are read back, and read() is the same table."""
    from arm4dof.experiments.campaign import dataset

    rows = [{**r.row(), **_metrics(k), "mcap_file": None} for k, r in enumerate(_runs())]
    data2 = RunDataset(out / "runs2")
    data2.write_chunk("c1", rows[:4])
    monkeypatch.setattr(dataset, "KEEP_WRITTEN_BYTES", data2._kept_bytes + 1)
    data2.write_chunk("c2", rows[4:])
    assert list(data2._written) == ["part-c1.parquet"]  # the second would pass the bound: read back
    assert data2.read().equals(RunDataset(out / "runs2").read())


def test_the_report_names_an_s_that_every_run_shares(tmp_path) -> None:
    """One S of eq 96 for every synergy run (weights = "paper" not swept) is not in the series' labels: the
    summary names it on its model line; a swept one is in the labels."""
    data, record = RunDataset(tmp_path / "runs"), campaign_provenance("unit", "[campaign]\nname = 'unit'\n")
    runs = [RunSpec(run_id="v0", controller="velocity", weights="paper"), RunSpec(run_id="g0", controller="geometric")]
    data.write_chunk("c1", [{**r.row(), **_metrics(k), "mcap_file": None} for k, r in enumerate(runs)],
                     provenance=record)
    write_report(data.read(), tmp_path, name="unit")
    text = (tmp_path / "summary.md").read_text()
    assert "; S of eq 96 (weights) paper; site H;" in text
    assert "; reach start (1, 1, 1) m; reach end (1.2, 0.6, 1.1) m" in text  # one reach for every run: named


def test_the_error_energy_plot_draws_saturated_runs_hollow_and_says_so(tmp_path, monkeypatch) -> None:
    """A saturated run's losses leave out what the current limit dissipates: the plot draws it hollow, in a
    legend entry of its own, beside the filled runs that did not saturate."""
    from arm4dof.experiments.campaign import report_plots

    data, record = RunDataset(tmp_path / "runs"), campaign_provenance("unit", "[campaign]\nname = 'unit'\n")
    runs = [RunSpec(run_id=f"v{i}", controller="velocity", end_m=e) for i, e in enumerate(ENDS)]
    rows = [{**r.row(), **_metrics(k), "mcap_file": None} for k, r in enumerate(runs)]
    rows[1]["saturated_steps"] = 4
    data.write_chunk("c1", rows, provenance=record)
    made, real = [], report_plots._figure
    monkeypatch.setattr(report_plots, "_figure", lambda *a, **k: made.append(real(*a, **k)) or made[-1])
    write_report(data.read(), tmp_path, name="unit")
    ax = made[0].axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["velocity (1)", "velocity, drives saturated: losses not like for like (1)"]
    filled, hollow = ax.collections
    assert filled.get_facecolors()[0][3] > 0 and len(hollow.get_facecolors()) == 0
