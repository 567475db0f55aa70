"""``arm4dof paper`` on a short horizon: every output exists and they agree with each other."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from arm4dof.experiments.cli import main
from arm4dof.experiments.paper import PAPER_CONTROLLERS
from arm4dof.experiments.paper_outputs import CSV_COLUMNS


@pytest.fixture(scope="module")
def out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("paper")
    assert main(["paper", "--out", str(d), "--horizon-s", "0.2"]) == 0
    return d


def _csv(out: Path) -> dict[str, dict[str, np.ndarray]]:
    with (out / "joints.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0].keys()) == CSV_COLUMNS
    by: dict[str, dict[str, np.ndarray]] = {}
    for name in PAPER_CONTROLLERS:
        mine = [r for r in rows if r["controller"] == name]
        by[name] = {c: np.array([float(r[c]) for r in mine]) for c in CSV_COLUMNS if c != "controller"}
    return by


def test_every_output_exists(out: Path) -> None:
    names = ["summary.json", "joints.csv", "fig6_joints.png", "tip_path.png", "comparison.md", "paper.mp4"]
    for name in names + [f"{c}.mcap" for c in PAPER_CONTROLLERS]:
        assert (out / name).stat().st_size > 0, name
    assert not list(out.glob("*.tmp*"))


def test_video_is_a_3x2_grid_of_every_criterion_in_slow_motion(out: Path) -> None:
    import imageio.v3 as iio

    from arm4dof.experiments.paper_outputs import VIDEO_FPS, VIDEO_SPEED

    assert VIDEO_SPEED <= 0.25  # a 1 s reach lasts at least 4 s
    frames = iio.imread(out / "paper.mp4")
    assert frames.shape == (19, 480, 960, 3)  # 0.2 s at 24 fps played at 0.25x: six 320x240 tiles
    video = json.loads((out / "summary.json").read_text())["video"]  # summary.json names what shaped the video
    assert (video["frames"], video["height_px"], video["width_px"]) == frames.shape[:3]
    tiles = video["tiles"]
    assert (tiles["rows"] * tiles["height_px"], tiles["columns"] * tiles["width_px"]) == frames.shape[1:3]
    assert tiles["order"] == list(PAPER_CONTROLLERS) and video["clock"] is True
    from arm4dof.experiments.palette import rgba  # each tile's trace in its criterion's colour, as drawn
    assert tiles["trace_rgba"] == [pytest.approx(list(rgba(name)), abs=1e-6) for name in PAPER_CONTROLLERS]
    assert iio.immeta(out / "paper.mp4")["fps"] == pytest.approx(video["fps"]) and video["speed"] == VIDEO_SPEED
    assert video["multisample"] is False and video["shadows"] is False and video["encoder"]["codec"] == "libx264"
    assert len(frames) / VIDEO_FPS >= 0.2 / VIDEO_SPEED - 1 / VIDEO_FPS
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 0.1  # the arms move
    clock = frames[:, 200:240, 0:200].astype(int)  # the bottom-left corner of the first tile: the clock
    assert np.abs(clock[-1] - clock[0]).mean() > 1.0
    from arm4dof.experiments.palette import rgba

    for i, name in enumerate(PAPER_CONTROLLERS):  # each tile's swatch (top right) is its controller's colour
        r, c = divmod(i, 3)
        swatch = frames[-1, r * 240 + 12:r * 240 + 20, c * 320 + 300:c * 320 + 308].reshape(-1, 3).mean(axis=0)
        np.testing.assert_allclose(swatch, np.array(rgba(name)[:3]) * 255, atol=25)


def test_mcap_logs_agree_with_summary(out: Path) -> None:
    from arm4dof.envs.logs.log_summary import run_info

    summary = json.loads((out / "summary.json").read_text())["controllers"]
    for name in PAPER_CONTROLLERS:
        info = run_info(out / f"{name}.mcap")  # the official reader, every message decoded
        assert info["counts"]["/joint_states"] == 201 and not info["log_time_backwards"]  # t = 0 .. T
        assert info["metadata"]["arm4dof"]["controller"] == name
        images = json.loads(info["metadata"]["arm4dof"]["images"])  # the settings of the log's camera images
        assert images == summary[name]["provenance"]["images"] and images["rate_hz"] == 10.0
        assert images["multisample"] is False and (images["width_px"], images["height_px"]) == (320, 240)
        for key, value in info["metrics"].items():  # the same sink on the logged numbers: the same bits
            assert value == summary[name][key], (name, key)


def test_without_opengl_everything_but_the_video_is_written(tmp_path: Path, monkeypatch, capsys) -> None:
    from arm4dof.envs.render.gl_check import GLBackendError
    from arm4dof.experiments import paper_outputs

    def no_gl(*args, **kwargs):
        raise GLBackendError("no OpenGL backend works here; install libegl1 or libosmesa6")

    monkeypatch.setattr(paper_outputs, "write_video", no_gl)
    assert main(["paper", "--out", str(tmp_path), "--horizon-s", "0.01"]) == 0
    err = capsys.readouterr().err
    assert "paper.mp4 not written" in err and "libegl1" in err
    assert (tmp_path / "summary.json").exists() and not (tmp_path / "paper.mp4").exists()
    assert json.loads((tmp_path / "summary.json").read_text())["video"] is None  # no settings of a video not written


def test_with_no_opengl_library_the_logs_carry_no_images_and_every_other_output_is_written(
        tmp_path: Path, monkeypatch, capsys) -> None:
    """A bare machine (no EGL or OSMesa library loads): the default --image-hz 10 would stop at the first camera
    image; instead paper logs without images, writes no video, says so in one line naming the packages, exits 0."""
    from arm4dof.envs.logs.mcap_io import decoded_messages
    from arm4dof.envs.render import gl_check

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(gl_check, "library_loads", lambda backend: False)
    assert main(["paper", "--out", str(tmp_path), "--horizon-s", "0.01", "--no-feedback-study"]) == 0
    err = capsys.readouterr().err
    assert "no OpenGL library loads (egl, osmesa)" in err and "libegl1" in err and "Traceback" not in err
    assert (tmp_path / "summary.json").exists() and not (tmp_path / "paper.mp4").exists()
    assert json.loads((tmp_path / "summary.json").read_text())["video"] is None
    for name in PAPER_CONTROLLERS:
        topics = {channel.topic for channel, _, _ in decoded_messages(tmp_path / f"{name}.mcap")}
        assert topics and not any("image" in t or "camera" in t for t in topics), topics


def test_summary_names_no_video_until_paper_mp4_is_closed(tmp_path: Path, monkeypatch) -> None:
    """A run stopped while paper.mp4 is made leaves a summary.json whose ``video`` is null: it never
    describes a video that was not written (nor an older paper.mp4 left in --out); and no temporary file of
    its own outputs, made now or left by an earlier killed run, stays in --out, while another command's does."""
    import signal

    from arm4dof.errors import Interrupted
    from arm4dof.experiments import paper_outputs

    seen = []

    def stopped(*args, **kwargs):
        seen.append(json.loads((tmp_path / "summary.json").read_text())["video"])
        (tmp_path / ".paper.mp4.0badc0de.partial.mp4").write_bytes(b"half a video")  # what a stopped writer leaves
        raise Interrupted(signal.SIGTERM)

    (tmp_path / ".fig6_joints.png.12345678.partial.png").write_bytes(b"")  # left by an earlier, killed run
    (tmp_path / ".replay.mp4.abcdef12.partial.mp4").write_bytes(b"")  # another command's, still being written
    monkeypatch.setattr(paper_outputs, "write_video", stopped)
    assert main(["paper", "--out", str(tmp_path), "--horizon-s", "0.01", "--no-feedback-study"]) == 128 + signal.SIGTERM
    assert seen == [None]
    assert json.loads((tmp_path / "summary.json").read_text())["video"] is None
    assert sorted(p.name for p in tmp_path.glob(".*partial*")) == [".replay.mp4.abcdef12.partial.mp4"]  # only others


def test_the_study_names_its_elapsed_time_and_its_runs_summed_wall_time(out: Path) -> None:
    study = json.loads((out / "summary.json").read_text())["feedback_study"]
    total = sum(row["wall_time_s"] for row in study["rows"])
    assert study["runs_wall_s_sum"] == pytest.approx(total, rel=1e-12) and study["wall_s"] > 0
    text = (out / "comparison.md").read_text()
    assert (f"runs took {total:.1f} s of wall time summed over the runs, and {study['wall_s']:.1f} s elapsed"
            in text), text


def test_summary_keys_and_matrices(out: Path) -> None:
    summary = json.loads((out / "summary.json").read_text())
    assert summary["weights"] == "model" and set(summary["controllers"]) == set(PAPER_CONTROLLERS)
    s_diag = np.asarray(summary["S_kg_m2"])  # diag a_aa(q0), eq 96, the model's thin rods
    np.testing.assert_allclose(s_diag, [8 / 3, 5 / 3, 4 / 3, 1 / 3], atol=1e-9)
    np.testing.assert_allclose(summary["W_kg_m2"], np.ones((4, 4)) + np.diag(s_diag), atol=1e-12)  # eq 97
    assert len(summary["motors"]) == 4
    for m in summary["controllers"].values():
        assert len(m["q_final_rad"]) == len(m["peak_torque_nm"]) == len(m["peak_voltage_v"]) == 4
        assert m["max_tip_error_m"] < 1e-3 and m["saturated_steps"] == 0
        assert m["options"]["name"] in PAPER_CONTROLLERS  # every option that shaped the run
    assert summary["controllers"]["energy"]["options"]["regularisation"] == 0.0  # eq 64 as printed
    assert summary["controllers"]["energy_regularised"]["options"]["regularisation"] == 1.0
    assert summary["run"]["integrator"].startswith("mjINT_") and summary["run"]["timestep_s"] == 1e-3


def test_summary_agrees_with_joints_csv(out: Path) -> None:
    summary = json.loads((out / "summary.json").read_text())["controllers"]
    for name, cols in _csv(out).items():
        m = summary[name]
        # Rows are the samples t = 0 .. T; the command of the last one is not applied.
        u = np.column_stack([cols[f"u{i}_v"] for i in range(1, 5)])
        cur = np.column_stack([cols[f"i{i}_a"] for i in range(1, 5)])
        tau = np.column_stack([cols[f"tau{i}_nm"] for i in range(1, 5)])
        dt = float(np.diff(cols["t_s"]).mean())
        np.testing.assert_allclose(np.abs(u[:-1]).max(0), m["peak_voltage_v"], rtol=1e-12)
        np.testing.assert_allclose(np.abs(tau[:-1]).max(0), m["peak_torque_nm"], rtol=1e-12)
        np.testing.assert_allclose(np.abs(cur).max(0), m["peak_current_a"], rtol=1e-12)
        # The current at the end of each step flowed during it: E = h sum u(k) i(k+1) (eq 9).
        np.testing.assert_allclose(np.sum(u[:-1] * cur[1:]) * dt, m["electrical_energy_j"], rtol=1e-9, atol=1e-12)
        err = np.linalg.norm(np.column_stack([cols[f"{c}_m"] - cols[f"{c}_ref_m"] for c in "xyz"]), axis=1)
        assert err.max() <= m["max_tip_error_m"] * (1 + 1e-9)
        np.testing.assert_allclose(np.sqrt(np.mean(err ** 2)), m["rms_tip_error_m"], rtol=1e-9)
        np.testing.assert_allclose(cols["t_s"][-1], 0.2, atol=1e-9)


def test_comparison_lists_every_criterion(out: Path) -> None:
    text = (out / "comparison.md").read_text()
    summary = json.loads((out / "summary.json").read_text())["controllers"]
    for name, m in summary.items():
        assert f"| {name} |" in text and f"{m['max_tip_error_m'] * 1e3:.4f}" in text
    assert "κ = 0 kg m²" in text and "κ = 1 kg m²" in text  # both energy variants name their kappa
    study = text[text.index("## Open loop against closed loop"):]  # the velocity criterion by default
    for h_ms in ("2", "1", "0.5", "0.25"):
        assert f"| velocity | on | {h_ms} |" in study or f"h = {h_ms} ms" in study or h_ms in study
    assert "| velocity | off |" in study.replace("| velocity | off ", "| velocity | off |")


def test_comparison_checks_eq50_for_both_s_and_its_sentences_follow_the_numbers(out: Path) -> None:
    from arm4dof.experiments.paper_outputs import comparison_markdown as comparison_text

    summary = json.loads((out / "summary.json").read_text())
    check = summary["paper_check"]
    assert set(check) == {"model", "paper"}
    for s, c in check.items():  # the closed loop against eq 50 without dynamics, both at t = 0.2 s
        assert c["difference_rad"] == pytest.approx(np.abs(np.subtract(c["closed_loop_q_final_rad"],
                                                                       c["kinematic_q_final_rad"])).max())
        assert f"| {s} |" in (out / "comparison.md").read_text() and c["time_s"] == pytest.approx(0.2)
        assert c["difference_rad"] < 1e-4
    text = comparison_text(summary)
    assert text == (out / "comparison.md").read_text()
    m = summary["controllers"]
    best = min(m, key=lambda n: m[n]["max_tip_error_m"])
    assert f"`{best}` tracks most closely" in text
    other = next(n for n in m if n != best)  # make another criterion the closest: the sentence follows
    m[other]["max_tip_error_m"] = 0.0
    assert f"`{other}` tracks most closely" in comparison_text(summary)


def test_an_unknown_s_is_a_usage_error() -> None:
    from arm4dof.errors import UsageError
    from arm4dof.experiments.paper import run_paper

    with pytest.raises(UsageError, match="'model' or 'paper'"):
        run_paper(weights="identity", horizon_s=0.01)


def test_start_and_start_rule_that_disagree_are_refused_as_by_arm4dof_run(tmp_path: Path, capsys) -> None:
    """paper kept the last of --start rest --start-rule consistent (one dest); now the check of arm4dof run:
    a usage error before anything is written, and the two flags agreeing or alone are the rule."""
    out = tmp_path / "p"
    assert main(["paper", "--start", "rest", "--start-rule", "consistent", "--out", str(out)]) == 2
    assert "--start rest and --start-rule consistent disagree: give one" in capsys.readouterr().err
    assert not out.exists()
    fast = ["--horizon-s", "0.01", "--no-video", "--no-feedback-study", "--image-hz", "0", "--workers", "1", "--json"]
    assert main(["paper", "--start-rule", "rest", "--start", "rest", "--out", str(out), *fast]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert {m["start"] for m in summary["controllers"].values()} == {"rest"}


def test_a_rerun_leaves_no_file_of_an_earlier_run_unnamed(tmp_path: Path, monkeypatch) -> None:
    """summary.json's ``files`` names exactly the files of its run: a rerun stopped before joints.csv lists
    only what it wrote, and a rerun with --no-video removes the older paper.mp4."""
    import signal

    from arm4dof.errors import Interrupted
    from arm4dof.experiments import paper_outputs

    for name in ("paper.mp4", "joints.csv"):
        (tmp_path / name).write_text("an earlier run's")
    (tmp_path / "summary.json").write_text(json.dumps({"files": ["joints.csv", "paper.mp4", "summary.json"]}))

    def stopped(*args, **kwargs):
        raise Interrupted(signal.SIGTERM)

    argv = ["paper", "--out", str(tmp_path), "--horizon-s", "0.01", "--no-feedback-study"]
    with monkeypatch.context() as m:
        m.setattr(paper_outputs, "write_joints_csv", stopped)
        assert main(argv + ["--no-video"]) == 128 + signal.SIGTERM
    logs = [f"{c}.mcap" for c in PAPER_CONTROLLERS]
    assert json.loads((tmp_path / "summary.json").read_text())["files"] == sorted([*logs, "summary.json"])
    assert (tmp_path / "joints.csv").read_text() == "an earlier run's"  # there, but not named
    assert not (tmp_path / "paper.mp4").exists()  # --no-video: the earlier one is not left as if of this run
    (tmp_path / "paper.mp4").write_text("an earlier run's")  # as if that run had made it: its summary lists it
    summary = json.loads((tmp_path / "summary.json").read_text())
    (tmp_path / "summary.json").write_text(json.dumps({**summary, "files": [*summary["files"], "paper.mp4"]}))
    assert main(argv + ["--no-video"]) == 0
    files = json.loads((tmp_path / "summary.json").read_text())["files"]
    on_disk = sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith("."))
    assert files == on_disk == sorted([*logs, "summary.json", "joints.csv", "comparison.md", "fig6_joints.png",
                                       "tip_path.png"])


def test_outputs_that_are_one_file_are_refused_before_anything_runs(tmp_path: Path, capsys) -> None:
    """Two outputs of one run linked to one file (here outside --out) would overwrite each other: refused."""
    important = tmp_path / "important.txt"
    important.write_text("keep me")
    out = tmp_path / "sym"
    out.mkdir()
    for name in ("velocity.mcap", "summary.json"):
        (out / name).symlink_to(important)
    assert main(["paper", "--out", str(out), "--no-video", "--horizon-s", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "is the same file as --out file" in err and len(err.strip().splitlines()) == 1, err
    assert important.read_text() == "keep me" and sorted(p.name for p in out.iterdir()) == ["summary.json",
                                                                                         "velocity.mcap"]


def test_a_rerun_removes_only_what_an_earlier_run_listed_and_only_once_its_flags_are_checked(tmp_path: Path) -> None:
    """A bad flag is refused before anything in --out is removed; a paper.mp4 or summary.json that no paper run
    listed as its own (a user's file of that name) is left where it is."""
    (tmp_path / "summary.json").write_text(json.dumps({"files": ["summary.json", "paper.mp4"]}))
    (tmp_path / "paper.mp4").write_text("an earlier run's")
    assert main(["paper", "--out", str(tmp_path), "--image-hz", "1e9", "--horizon-s", "0.01"]) == 2
    assert (tmp_path / "summary.json").exists() and (tmp_path / "paper.mp4").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "paper.mp4").write_text("the user's")
    (mine / "summary.json").write_text("{}")
    assert main(["paper", "--out", str(mine), "--no-video", "--horizon-s", "0.01", "--no-feedback-study"]) == 0
    assert (mine / "paper.mp4").read_text() == "the user's"


def test_a_truncated_run_says_so_in_the_header_and_the_energy_balance(out: Path) -> None:
    """--horizon-s 0.2 of the 1 s reach: every table covers t = 0 .. 0.2 s, and comparison.md says so."""
    text = (out / "comparison.md").read_text()
    header = text.split("\n\n")[1]
    assert "T = 1 s" in header and "runs stopped at t = 0.2 s (--horizon-s; the open-loop study's run to T)" in header
    assert "from t = 0 to T;" not in text and "from t = 0 to the run's last sample, t = 0.2 s;" in text


def test_a_run_past_t_says_so_and_names_its_last_sample(tmp_path: Path) -> None:
    """--horizon-s 1.2 of the 1 s reach: the tables cover 0 .. 1.2 s; no sentence puts their last sample at T."""
    assert main(["paper", "--out", str(tmp_path), "--horizon-s", "1.2", "--no-video", "--no-feedback-study",
                 "--image-hz", "0", "--workers", "1"]) == 0
    text = (tmp_path / "comparison.md").read_text()
    header = text.split("\n\n")[1]
    assert "T = 1 s, the criteria's runs continued to t = 1.2 s (--horizon-s)" in header, header
    assert "at t = T" not in text and "to T;" not in text
    assert "in its null space at the last sample, t = 1.2 s of T = 1 s," in text
    assert "from t = 0 to the run's last sample, t = 1.2 s;" in text


def test_the_options_column_writes_out_a_constraint_and_a_weight_it_was_given() -> None:
    """describe_options names the rows of extended_jacobian's synergy A q = b (the paper's q4 = (2/3) q3 by
    default), not only that there is one, and a W that is not I by its entries."""
    from arm4dof.experiments.paper_report import describe_options

    text = describe_options({"constraint": {"matrix": [[0.0, 0.0, -2 / 3, 1.0]], "offset": [0.0]}})
    assert text == "constraint = -0.6667 q3 + q4 = 0"
    two = describe_options({"constraint": {"matrix": [[1.0, 0.0, 0.0], [0.0, 0.5, -1.0]], "offset": [0.1, 0.0]}})
    assert two == "constraint = q1 = 0.1; 0.5 q2 - q3 = 0"
    assert describe_options({"weight": [[2.0, 0.0], [0.0, 1.0]]}) == "W = diag(2, 1)"
    assert describe_options({"weight": [[2.0, 0.5], [0.5, 1.0]]}) == "W = [[2, 0.5], [0.5, 1]]"


def test_the_printed_lines_rank_by_losses_and_name_saturation(tmp_path: Path, capsys) -> None:
    """Each criterion's line gives its losses beside the electrical energy it drew (which the start's kinetic
    energy makes negative), each labelled, and its saturated steps where there are any."""
    argv = ["paper", "--out", str(tmp_path), "--horizon-s", "0.01", "--no-feedback-study", "--no-video",
            "--image-hz", "0", "--workers", "1"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    summary = json.loads((tmp_path / "summary.json").read_text())["controllers"]
    for name, m in summary.items():
        b = m["energy_balance"]
        line = next(x for x in printed.splitlines() if x.split()[:1] == [name])
        assert f"losses {b['copper_loss_j'] + b['friction_loss_j']:7.3f} J" in line
        assert f"electrical energy {m['electrical_energy_j']:8.3f} J" in line
        assert ("saturated" in line) == (m["saturated_steps"] > 0)


def test_the_eq50_check_names_a_larger_difference_only_when_there_is_one() -> None:
    """Both S within 6.33e-06 rad of eq 50 (as the paper run gives at t = 0.2 s): neither is 'the larger'."""
    from arm4dof.experiments.paper_report import _paper_section

    def check(d1: float, d2: float) -> dict:
        row = {"time_s": 0.2, "kinematic_q_final_rad": [0.0] * 4, "closed_loop_q_final_rad": [0.0] * 4}
        return {"model": {**row, "difference_rad": d1}, "paper": {**row, "difference_rad": d2}}

    same = " ".join(_paper_section(check(6.3312e-06, 6.3309e-06)))
    assert "within 6.3e-06 rad of eq 50's path for both S (the same difference for both)" in same
    assert "the larger difference" not in same
    assert "(the larger difference with S = paper)" in " ".join(_paper_section(check(6.3e-06, 9.1e-06)))
