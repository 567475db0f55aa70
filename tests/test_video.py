"""Video: H.264 mp4 that decodes, with the expected frame count and size, and frames that change."""

from __future__ import annotations

import imageio.v2 as iio2
import numpy as np
import pytest

from arm4dof.envs.render.video import write_grid_video, write_video
from arm4dof.experiments.cli import main
from arm4dof.experiments.reach import run_reach


def _frames(path):
    reader = iio2.get_reader(str(path), format="FFMPEG")
    try:
        return np.array([f for f in reader]), reader.get_meta_data()
    finally:
        reader.close()


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("vid") / "run.mcap"
    run = run_reach("velocity", duration_s=0.2, mcap_path=path, record_options={"image_rate_hz": 0.0})
    return path, run


def test_write_video_from_rollout(tmp_path, run_log):
    _, run = run_log
    n = write_video(run.trace, tmp_path / "a.mp4", fps=30, width=160, height=120)
    frames, meta = _frames(tmp_path / "a.mp4")
    assert n == 6 and frames.shape == (6, 120, 160, 3)  # 0.2 s x 30 fps, real time
    assert meta["codec"] == "h264" and meta["fps"] == pytest.approx(30)
    diffs = [np.abs(frames[k + 1].astype(int) - frames[k]).mean() for k in range(5)]
    assert min(diffs) > 0.05  # every frame differs from the one before


def test_cli_replay_and_grid(tmp_path, run_log, capsys):
    path, _ = run_log
    assert main(["video", "--from", str(path), "--out", str(tmp_path / "r.mp4"), "--size", "160x120"]) == 0
    frames, _ = _frames(tmp_path / "r.mp4")
    assert frames.shape == (6, 120, 160, 3)
    assert main(["video", "--from", str(path), "--from", str(path), "--grid", "--out",
                 str(tmp_path / "g.mp4"), "--size", "80x60"]) == 0
    grid, _ = _frames(tmp_path / "g.mp4")
    assert grid.shape == (6, 60, 160, 3)
    np.testing.assert_allclose(grid[:, :, :80].mean(), grid[:, :, 80:].mean(), rtol=0.02)  # same run twice


def test_grid_pads_a_shorter_run(tmp_path, run_log):
    _, run = run_log
    short = run_reach("velocity", duration_s=0.1).trace
    n = write_grid_video([run.trace, short], tmp_path / "p.mp4", fps=30, tile_width=80, tile_height=60)
    assert n == 6 and _frames(tmp_path / "p.mp4")[0].shape == (6, 60, 160, 3)
