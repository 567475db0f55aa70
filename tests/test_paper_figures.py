"""The paper run's figures: every label is inside the image and clear of the other axes, whatever the
numbers' widths (the margins come from matplotlib's constrained layout, not from fixed fractions)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from arm4dof.experiments import paper_outputs
from arm4dof.experiments.paper import paper_run


@pytest.fixture(scope="module")
def runs():
    kwargs = {"weights": "model", "horizon_s": 0.05, "mcap_dir": None, "image_hz": 0.0, "start": "consistent"}
    return [paper_run(name, **kwargs) for name in ("velocity", "energy")]


def _wide(runs, scale: float):
    """Copies of ``runs`` whose joint angles are scaled by ``scale`` (wider tick labels than the paper's)."""
    out = copy.deepcopy(runs)
    for r in out:
        r.run.trace.q_rad = r.run.trace.q_rad * scale + 0.001 * scale
        r.run.trace.tip_m = r.run.trace.tip_m * scale
    return out


@pytest.mark.parametrize("write", [paper_outputs.write_joint_figure, paper_outputs.write_tip_figure])
@pytest.mark.parametrize("scale", [1.0, -123456.789, 1e-7])
def test_every_label_of_a_figure_is_inside_it(tmp_path: Path, runs, write, scale, monkeypatch) -> None:
    import matplotlib.pyplot as plt

    figures = []
    real_close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: figures.append(fig))
    write(tmp_path, _wide(runs, scale))
    (fig,) = figures
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    try:
        drawn = [ax.get_tightbbox(renderer) for ax in fig.axes]  # the axes with their drawn labels and ticks
        assert not [(a, b) for a in range(len(drawn)) for b in range(a + 1, len(drawn)) if drawn[a].overlaps(drawn[b])]
        drawn += [t.get_window_extent(renderer) for t in fig.texts if t.get_text()]  # the suptitle
        for extent in drawn:
            assert box.x0 - 1 <= extent.x0 and extent.x1 <= box.x1 + 1, (extent, box)
            assert box.y0 - 1 <= extent.y0 and extent.y1 <= box.y1 + 1, (extent, box)
    finally:
        real_close(fig)


def test_joints_csv_gives_back_every_sample_bit_for_bit(tmp_path: Path, runs) -> None:
    """joints.csv: the columns in order, one CRLF row per sample and controller (the csv module's
    dialect), t to the microsecond and every other value as the float that was simulated, exactly."""
    import csv

    paper_outputs.write_joints_csv(tmp_path, runs)
    raw = (tmp_path / "joints.csv").read_bytes()
    assert raw.endswith(b"\r\n") and raw.count(b"\r\n") == 1 + sum(len(r.run.trace.time_s) for r in runs)
    with (tmp_path / "joints.csv").open(newline="") as fh:
        header, *rows = list(csv.reader(fh))
    assert header == paper_outputs.CSV_COLUMNS
    k = 0
    for r in runs:
        tr = r.run.trace
        want = np.column_stack([tr.q_rad, tr.qd_rad_s, tr.torque_nm, tr.voltage_v, tr.current_a, tr.tip_m, tr.ref_m])
        mine = rows[k:k + len(tr.time_s)]
        k += len(tr.time_s)
        assert {row[1] for row in mine} == {r.name}
        assert [row[0] for row in mine] == ["%.6f" % t for t in tr.time_s]
        got = np.array([[float(v) for v in row[2:]] for row in mine])
        assert got.shape == want.shape and np.array_equal(got.view(np.int64), want.view(np.int64))


def test_naming_the_video_later_writes_the_summary_of_a_run_with_it(tmp_path: Path, runs) -> None:
    """summary.json rewritten with the video's settings once paper.mp4 is closed is the file
    write_summary writes when given them from the start, byte for byte."""
    import json

    video = {"frames": 3, "encoder": {"threads": 1}}
    paper_outputs.write_summary(tmp_path, runs, weights="model", video=video)
    whole = (tmp_path / "summary.json").read_bytes()
    first = paper_outputs.write_summary(tmp_path, runs, weights="model")
    assert json.loads((tmp_path / "summary.json").read_text())["video"] is None
    later = paper_outputs.summary_with_video(tmp_path, first, video)
    assert (tmp_path / "summary.json").read_bytes() == whole and later["video"] == video
    assert list(later) == list(first)  # the keys in the same order


def test_every_joints_csv_column_names_its_si_unit() -> None:
    """Each numeric column's name ends in its unit, and the unit is the quantity's: angles rad, rates rad/s,
    torques N m, voltages V, currents A, positions m, time s."""
    units = {"t": "s", "q": "rad", "qd": "rad_s", "tau": "nm", "u": "v", "i": "a", "x": "m", "y": "m", "z": "m"}
    for name in paper_outputs.CSV_COLUMNS:
        if name == "controller":
            continue
        quantity = name.split("_")[0].rstrip("1234")
        assert name.endswith("_" + units[quantity]), name


def _titles(tmp_path: Path, write, runs, monkeypatch) -> list[str]:
    """Every text of the figure ``write`` draws of ``runs``: its titles and its legends' entries."""
    import matplotlib.pyplot as plt

    figures, real_close = [], plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: figures.append(fig))
    write(tmp_path, runs)
    (fig,) = figures
    try:
        texts = [t.get_text() for t in fig.texts] + [ax.get_title() for ax in fig.axes]
        return texts + [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    finally:
        real_close(fig)


@pytest.mark.parametrize("write", [paper_outputs.write_joint_figure, paper_outputs.write_tip_figure])
def test_a_figure_names_the_options_of_its_runs(tmp_path: Path, runs, write, monkeypatch) -> None:
    """The title names S of eq 96, the start rule, h, T and the span drawn, as the runs used them; the tip
    figure's reference is the one they followed."""
    texts = " ".join(_titles(tmp_path, write, runs, monkeypatch))
    assert "S of eq 96 = model (velocity, acceleration), start consistent, h = 1 ms, T = 1 s, t = 0 to 0.05 s" in texts
    other = [paper_run("velocity", weights="paper", horizon_s=0.02, mcap_dir=None, image_hz=0.0, start="rest")]
    texts = " ".join(_titles(tmp_path, write, other, monkeypatch))
    assert "S of eq 96 = paper (velocity, acceleration), start rest, h = 1 ms, T = 1 s, t = 0 to 0.02 s" in texts
    if write is paper_outputs.write_tip_figure:
        assert "reference (eq 90 blended to rest)" in texts
    else:  # the joints followed the blended reach too, not eq 90 as printed
        assert "along the reach of eq 90 blended to rest (eq 91's timing)" in texts
