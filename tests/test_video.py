"""Video: H.264 mp4 that decodes, with the expected frame count and size, and frames that change."""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as iio2
import numpy as np
import pytest

from arm4dof.assets.build import ModelSource
from arm4dof.envs.render.grid import write_grid_video
from arm4dof.envs.render.video import write_video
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


def _segment_distance(p, a, b):
    """Distance from point p to the segment a-b (independent of the simplifier's chord formula)."""
    ab = b - a
    s = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-300), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + s * ab)))


def test_a_simplified_polyline_stays_within_its_tolerance():
    from arm4dof.envs.render.video import simplify_polyline

    t = np.linspace(0.0, 2.0 * np.pi, 400)
    helix = np.column_stack([np.cos(t), np.sin(t), 0.1 * t])
    for tol in (1e-2, 1e-3):
        idx = simplify_polyline(helix, tol)
        assert idx[0] == 0 and idx[-1] == len(helix) - 1 and np.all(np.diff(idx) > 0)
        for a, b in zip(idx[:-1], idx[1:]):
            assert all(_segment_distance(helix[k], helix[a], helix[b]) <= tol for k in range(a + 1, b))
    assert len(simplify_polyline(helix, 1e-3)) > len(simplify_polyline(helix, 1e-2)) > 4
    line = np.outer(np.linspace(0, 1, 50), [1.0, 2.0, 3.0])
    assert list(simplify_polyline(line, 1e-9)) == [0, 49]  # a straight line needs its two ends only
    assert list(simplify_polyline(np.zeros((5, 3)), 1e-3)) == [0, 4]  # no length, no crash


def test_a_pixel_at_the_reach_camera_matches_its_field_of_view():
    mujoco = pytest.importorskip("mujoco")
    from arm4dof.assets import load_model
    from arm4dof.envs.render.video import TracedRenderer

    model = load_model()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    try:
        renderer = TracedRenderer(model, width=320, height=240, camera="reach", shadows=False, multisample=False)
    except Exception as exc:  # noqa: BLE001 - no OpenGL here
        pytest.skip(f"no OpenGL: {exc}")
    cam = model.camera("reach")
    eye = data.cam_xpos[cam.id]
    point = eye + 2.0 * data.cam_xmat[cam.id].reshape(3, 3)[:, 2] * -1.0  # 2 m straight ahead
    expected = 2.0 * 2.0 * np.tan(np.radians(model.cam_fovy[cam.id]) / 2) / 240
    assert renderer.pixel_size_m(data, point[None, :]) == pytest.approx(expected, rel=1e-3)
    renderer.close()


def test_an_aborted_video_is_deleted_without_a_stray_warning(tmp_path, caplog) -> None:
    """Aborting before any frame (a worker stopped while the first frames render) leaves no file and says
    nothing: imageio-ffmpeg's "No frames have been written" is about a file that is being deleted."""
    from arm4dof.envs.render.encoder import VideoEncoder

    enc = VideoEncoder(tmp_path / "v.mp4", width=16, height=16, fps=10.0)
    with caplog.at_level("WARNING"):
        enc.abort()
    assert not (tmp_path / "v.mp4").exists() and list(tmp_path.iterdir()) == []
    assert caplog.records == [], [r.getMessage() for r in caplog.records]


def test_each_frame_draws_the_tip_trace_so_far():
    """A tip trace along a half circle in the reach camera's image plane: each frame of ``render_frames``
    shows the whole trace up to its sample (the same pixels as every sample drawn, to the simplification's
    quarter pixel), more of it frame by frame."""
    import mujoco

    from arm4dof.assets import load_model
    from arm4dof.envs.logs.logged_trajectory import Trajectory
    from arm4dof.envs.render.video import TracedRenderer, render_frames

    model = load_model()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = model.camera("reach").id
    right, up, back = data.cam_xmat[cam].reshape(3, 3).T  # the camera looks along -back
    centre = data.cam_xpos[cam] - 1.5 * back
    angle = np.linspace(0.0, np.pi, 101)
    tip = centre + 0.3 * (np.cos(angle)[:, None] * right + np.sin(angle)[:, None] * up)
    traj = Trajectory(time_s=np.linspace(0.0, 1.0, 101), joint_names=[model.joint(j).name for j in range(model.njnt)],
                      q_rad=np.zeros((101, model.njnt)), tip_m=tip, ref_m=np.repeat(centre[None], 101, axis=0))
    renderer = TracedRenderer(model, width=160, height=120, camera="reach", shadows=False, multisample=False)
    try:
        frames = list(render_frames(traj, renderer, fps=10.0))
        drawn, wrong = [], []
        for k, frame in enumerate(frames):
            i = 100 if k == len(frames) - 1 else 10 * k  # the frame's sample (t = k / 10 s), the last one's t = T
            bare = renderer.render_traced(data, path_m=traj.ref_m[[0, -1]])
            every = renderer.render_traced(data, path_m=traj.ref_m[[0, -1]], trace_m=tip[:i + 1])
            drawn.append(int((np.abs(frame.astype(int) - bare).max(axis=2) > 32).sum()))
            wrong.append(int((np.abs(frame.astype(int) - every).max(axis=2) > 32).sum()))
    finally:
        renderer.close()
    assert len(frames) >= 10 and drawn[0] == 0 and drawn[-1] > 150, drawn  # ~0.3 m * pi at ~1.5 m: 150+ px
    assert all(b >= a for a, b in zip(drawn, drawn[1:])) and drawn[5] < drawn[-1], drawn
    # the simplified polyline rasterises a few edge pixels differently (at most 8 % here; the chord from the
    # first sample to the current one, say, would differ in more pixels than the trace has)
    assert all(w <= 0.15 * d for w, d in zip(wrong, drawn)), (wrong, drawn)


def test_the_encoder_uses_the_settings_it_names(tmp_path) -> None:
    """x264 writes the options it encoded with into the stream: those of ENCODER_SETTINGS (one thread, the
    preset's, the crf), and the frames decode to what was sent, within H.264's loss at that crf."""
    from arm4dof.envs.render.encoder import ENCODER_SETTINGS, VideoEncoder

    rng = np.random.default_rng(3)
    sent = [np.repeat(np.repeat(rng.integers(0, 256, (6, 8, 3), dtype=np.uint8), 40, 0), 40, 1) for _ in range(5)]
    enc = VideoEncoder(tmp_path / "v.mp4", width=320, height=240, fps=10.0)  # x264 would take 3 threads
    for frame in sent:
        enc.write(frame)
    assert enc.close() == 5
    raw = (tmp_path / "v.mp4").read_bytes()
    options = raw[raw.index(b"options: "):].split(b"\x00")[0].decode().split()
    assert f"threads={ENCODER_SETTINGS['threads']}" in options and f"crf={ENCODER_SETTINGS['crf']:.1f}" in options
    got, _ = _frames(tmp_path / "v.mp4")
    assert got.shape == (5, 240, 320, 3) and np.abs(got.astype(int) - np.array(sent, int)).mean() < 12


def test_a_grid_plan_draws_the_frames_its_tiles_would_draw_alone(run_log):
    """The polylines' vertices a grid plan finds once (without GL) are those each tile's renderer finds,
    and a chunk of the grid has each tile's own frames, pixel for pixel."""
    from arm4dof.envs.render.grid import grid_frames, grid_plan
    from arm4dof.envs.render.offscreen import process_renderers
    import mujoco

    from arm4dof.envs.render.video import (POLYLINE_TOLERANCE_PX, TracedRenderer, as_trajectory, render_frames,
                                           simplify_polyline)

    path, run = run_log
    plan = grid_plan([path, run.trace], columns=2, fps=10.0, tile_width=96, tile_height=72, shadows=False,
                     multisample=False, labels=["a", "b"])
    renderer = process_renderers().get(plan.model, width=96, height=72, camera="reach", shadows=False,
                                       multisample=False, kind=TracedRenderer)
    for traj, (path_idx, trace_idx) in zip(plan.trajs, plan.vertices):
        data = mujoco.MjData(plan.model)
        data.qpos[:] = traj.q_rad[0]
        mujoco.mj_forward(plan.model, data)
        tol = POLYLINE_TOLERANCE_PX * renderer.pixel_size_m(data, np.concatenate([traj.ref_m, traj.tip_m]))
        assert list(path_idx) == list(simplify_polyline(traj.ref_m, tol)) and len(trace_idx) >= 2
        assert list(trace_idx) == list(simplify_polyline(traj.tip_m, tol))
    chunk = grid_frames(plan, 1, 3)
    for i, traj in enumerate(plan.trajs):
        alone = list(render_frames(as_trajectory(traj), renderer, fps=10.0, n_frames=plan.n_frames,
                                   label=plan.labels[i], first=1, stop=3))
        for frame, tile in zip(chunk, alone):
            np.testing.assert_array_equal(frame[:, 96 * i:96 * (i + 1)], tile)


def _rewritten(src, dst, change):
    """Copy the run log ``src`` to ``dst`` message by message through the official writer, each decoded
    message passed through ``change(topic, index, msg)`` (return None to drop it)."""
    from mcap_protobuf.writer import Writer

    from arm4dof.envs.logs.mcap_io import decoded_messages

    counts: dict[str, int] = {}
    with open(dst, "wb") as fh:
        writer = Writer(fh)
        for channel, message, msg in decoded_messages(src):
            k = counts[channel.topic] = counts.get(channel.topic, -1) + 1
            msg = change(channel.topic, k, msg)
            if msg is not None:
                writer.write_message(channel.topic, msg, log_time=message.log_time, publish_time=message.log_time)
        writer.finish()
    return dst


def _with_metadata(src, dst, **entries):
    """Copy the run log ``src`` to ``dst`` record for record with the official reader and writer, its ``arm4dof``
    metadata's ``entries`` replaced."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as fin, open(dst, "wb") as fout:
        reader, writer = make_reader(fin), Writer(fout)
        writer.start()
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages():
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                               schemas[schema.id], channel.metadata)
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        for record in reader.iter_metadata():
            data = {**record.metadata, **entries} if record.name == "arm4dof" else record.metadata
            writer.add_metadata(record.name, data)
        writer.finish()
    return dst


def _set_first(topic, value, at=2):
    """A ``change`` for :func:`_rewritten` setting sample ``at`` of ``topic`` (its first coordinate) to ``value``."""
    def change(t, k, msg):
        if t == topic and k == at:
            if t == "/joint_states":
                msg.joints[0].position = value
            else:
                msg.pose.position.x = value
        return msg
    return change


@pytest.mark.parametrize("name, change, says", [
    ("no-tip", lambda t, k, m: None if t in ("/tip", "/tip/reference") else m,
     "lacks /tip and /tip/reference samples"),
    ("nan-q", _set_first("/joint_states", float("nan")), "/joint_states samples, the first at t = 0.002000 s"),
    ("huge-q", _set_first("/joint_states", 1e300), "/joint_states samples, the first at t = 0.002000 s"),
    ("nan-tip", _set_first("/tip", float("nan")), "/tip samples, the first at t = 0.002000 s"),
    ("inf-ref", _set_first("/tip/reference", float("inf")), "/tip/reference samples, the first at t = 0.002000 s"),
])
def test_a_log_that_cannot_be_replayed_is_refused_in_one_line(tmp_path, run_log, capsys, name, change, says):
    path, _ = run_log
    bad = _rewritten(path, tmp_path / f"{name}.mcap", change)
    assert main(["video", "--from", str(bad), "--out", str(tmp_path / "x.mp4"), "--size", "80x60"]) == 1
    err = capsys.readouterr().err.strip()
    assert says in err and str(bad) in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "x.mp4").exists()


def test_a_log_is_replayed_on_the_model_it_names_and_only_if_that_file_is_unchanged(tmp_path, capsys):
    """A log of another arm replays on its recorded model file (checked by hash), or on --model."""
    import shutil

    from conftest import MODELS_DIR

    model = tmp_path / "arm7.xml"
    shutil.copy(MODELS_DIR / "arm7.xml", model)
    log = tmp_path / "a7.mcap"
    run_reach("velocity", duration_s=0.05, model_file=model, mcap_path=log, record_options={"image_rate_hz": 0.0})
    video = ["video", "--from", str(log), "--size", "80x60", "--out"]
    assert main(video + [str(tmp_path / "one.mp4")]) == 0
    assert main(video + [str(tmp_path / "grid.mp4"), "--from", str(log), "--grid"]) == 0
    assert _frames(tmp_path / "grid.mp4")[0].shape == (2, 60, 160, 3)
    capsys.readouterr()
    text = model.read_text()
    model.write_text(text.replace("<geom", '<geom rgba="1 0 0 1"', 1))  # edited: compiles to another model
    assert main(video + [str(tmp_path / "x.mp4")]) == 1
    assert f"recorded on {model} (sha256" in capsys.readouterr().err
    moved = model.rename(tmp_path / "moved.xml")
    assert main(video + [str(tmp_path / "x.mp4")]) == 1
    assert f"recorded on {model}, which is missing: give the model with --model" in capsys.readouterr().err
    assert main(video + [str(tmp_path / "x.mp4"), "--model", str(moved)]) == 0
    assert main(video + [str(tmp_path / "x.mp4"), "--from", str(log), "--grid", "--from",
                         str(tmp_path / "one.mp4")]) == 1  # not a log: still one line
    capsys.readouterr()
    shipped = tmp_path / "shipped.mcap"
    run_reach("velocity", duration_s=0.01, mcap_path=shipped, record_options={"image_rate_hz": 0.0})
    assert main(video + [str(tmp_path / "x.mp4"), "--model", str(moved), "--from", str(shipped), "--grid"]) == 1
    assert "recorded on another model; give that one with --model" in capsys.readouterr().err  # for every run
    model.write_text(text)
    assert main(video + [str(tmp_path / "x.mp4"), "--from", str(shipped), "--grid"]) == 2
    assert "recorded on different ones" in capsys.readouterr().err


def test_logs_of_one_arm_replay_whatever_their_timestep_ranges_or_record(tmp_path, capsys):
    """The shipped arm's logs replay on it as shipped: one recorded with another timestep, one with the human
    joint ranges and one whose recorded hash is not today's (another MuJoCo, an edited asset) all replay, alone and
    side by side in a grid; a foreign arm recorded at another timestep replays on its unchanged file."""
    import shutil

    from conftest import MODELS_DIR

    logs = []
    for name, options in (("h05", {"timestep_s": 0.0005}), ("human", {"source": ModelSource(joint_limits="human")}),
                          ("plain", {})):
        logs.append(tmp_path / f"{name}.mcap")
        run_reach("velocity", duration_s=0.02, mcap_path=logs[-1], record_options={"image_rate_hz": 0.0}, **options)
    old = _with_metadata(logs[-1], tmp_path / "old.mcap", model_sha256="0" * 64)
    video = ["video", "--size", "80x60", "--out"]
    for log in (*logs, old):
        assert main(video + [str(tmp_path / f"{log.stem}.mp4"), "--from", str(log)]) == 0, capsys.readouterr().err
    grid = [x for log in (*logs, old) for x in ("--from", str(log))]
    assert main(video + [str(tmp_path / "grid.mp4"), "--grid", *grid]) == 0, capsys.readouterr().err
    model = tmp_path / "arm7.xml"
    shutil.copy(MODELS_DIR / "arm7.xml", model)
    log7 = tmp_path / "a7.mcap"
    run_reach("velocity", duration_s=0.02, model_file=model, timestep_s=0.0005, mcap_path=log7,
              record_options={"image_rate_hz": 0.0})
    assert main(video + [str(tmp_path / "a7.mp4"), "--from", str(log7)]) == 0, capsys.readouterr().err


def test_campaign_and_env_logs_of_a_foreign_arm_replay_on_their_recorded_model(tmp_path, capsys):
    """A campaign's log (here with scaled motors) and an env's RecordMcap log name their model as a run's log
    does; each replays on it without --model, its hash checked; a malformed recorded motor_scale is one line."""
    import shutil
    import tomllib

    from conftest import MODELS_DIR

    from arm4dof.envs.gym.arm_env import Arm4DOFEnv
    from arm4dof.envs.gym.record_wrapper import RecordMcap
    from arm4dof.envs.logs.log_model import log_model
    from arm4dof.envs.logs.mcap_io import metadata_of
    from arm4dof.envs.logs.provenance import model_sha256
    from arm4dof.experiments.campaign.batch_runner import run_chunk
    from arm4dof.experiments.campaign.spec import parse_spec

    model = tmp_path / "arm7.xml"
    shutil.copy(MODELS_DIR / "arm7.xml", model)
    spec = parse_spec(tomllib.loads(f'[campaign]\nmodel = "{model}"\nmcap = 1\n[sweep]\ncontroller = "velocity"\n'
                                    'duration_s = 0.02\nmotor_scale = [2.5]\n'))
    (row,) = run_chunk(list(spec.runs), nthread=1, mcap_dir=str(tmp_path / "mcap"))
    campaign_log = Path(row["mcap_file"])
    env = RecordMcap(Arm4DOFEnv(model_path=str(model)), str(tmp_path / "env.mcap"), policy="zero",
                     image_rate_hz=0.0)
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape))
    env.close()
    env_log = tmp_path / "env-episode-0.mcap"
    for log, scale in ((campaign_log, 2.5), (env_log, None)):
        record = metadata_of(log)["arm4dof"]
        assert record["model_file"] == str(model)
        rebuilt = log_model(log)
        assert model_sha256(rebuilt) == record["model_sha256"] and rebuilt.nv == 7
        if scale is not None:  # the motors as the run had them: the scaled R of the shipped file's motors
            from arm4dof.assets.build import build_model

            assert np.allclose(rebuilt.actuator_gainprm[:, 0], scale * build_model(model).actuator_gainprm[:, 0])
        assert main(["video", "--from", str(log), "--size", "80x60", "--out", str(tmp_path / f"{log.stem}.mp4")]) == 0
    capsys.readouterr()
    for value, says in (("-1", "records an unusable motor_scale (motor_scale must be finite and > 0, got -1.0)"),
                        ("Infinity", "records an unusable motor_scale (motor_scale must be finite and > 0, got inf)"),
                        ('"2.5"', "records motor_scale '2.5', which is not a number"),
                        ("2", "compiles with the recorded motor_scale 2 to sha256")):  # not the run's: named
        bad = _with_metadata(campaign_log, tmp_path / "bad.mcap", motor_scale=value)
        assert main(["video", "--from", str(bad), "--size", "80x60", "--out", str(tmp_path / "bad.mp4")]) == 1
        err = capsys.readouterr().err
        assert says in err and len(err.splitlines()) == 1, err


@pytest.mark.parametrize("grid", [False, True])
def test_a_log_time_far_out_is_refused_before_rendering(tmp_path, grid) -> None:
    """A last sample at t = 1e9 s (a damaged or forged log time) asked for 3e10 frames: the video ran forever."""
    from arm4dof.assets import load_model
    from arm4dof.envs.logs.logged_trajectory import Trajectory
    from arm4dof.errors import UsageError

    model = load_model()
    traj = Trajectory(time_s=np.array([0.0, 1e-3, 1e9]), joint_names=[model.joint(j).name for j in range(model.njnt)],
                      q_rad=np.zeros((3, model.njnt)), tip_m=np.ones((3, 3)), ref_m=np.ones((3, 3)))
    out = tmp_path / "v.mp4"
    with pytest.raises(UsageError, match="frames, more than"):
        if grid:
            write_grid_video([traj, traj], out, fps=30, tile_width=32, tile_height=24)
        else:
            write_video(traj, out, fps=30, width=32, height=24)
    assert not out.exists()
