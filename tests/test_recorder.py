"""MCAP run logs: read back with the official reader, against the rollout and independent kinematics."""

from __future__ import annotations

import io
import json

import imageio.v3 as iio
import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from arm4dof.assets import load_model
from arm4dof.envs.logs.foxglove import CUSTOM_SCHEMAS
from arm4dof.envs.logs.provenance import model_sha256
from arm4dof.experiments.cli import main
from arm4dof.experiments.reach import run_reach

SAMPLES = 201  # 0.2 s at 1 kHz: t = 0, 1 ms, ..., 0.2 s
PER_STEP = ("/joint_states", "/motors", "/tip", "/tip/reference", "/tf", "/controller")


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    """A 0.2 s energy-criterion run recorded with 10 Hz 160x120 images, and its decoded messages."""
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    run = run_reach("energy", duration_s=0.2, mcap_path=path,
                    record_options={"image_rate_hz": 10.0, "image_width": 160, "image_height": 120})
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        msgs = [(s.name, c.topic, m.log_time, d) for s, c, m, d in reader.iter_decoded_messages(log_time_order=False)]
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return path, run, msgs, meta


def _topic(msgs, topic):
    return [d for _, t, _, d in msgs if t == topic]


def test_counts_per_topic(logged):
    _, _, msgs, _ = logged
    counts = {t: sum(1 for _, tt, _, _ in msgs if tt == t) for t in {t for _, t, _, _ in msgs}}
    expected = {t: SAMPLES for t in PER_STEP} | {"/arm/scene": 1, "/camera/reach/image/compressed": 3,
                                                 "/camera/top/image/compressed": 3}  # images at 0, 0.1, 0.2 s
    assert counts == expected


def test_log_times_are_sim_time_and_never_go_backwards(logged):
    _, run, msgs, _ = logged
    times = np.array([t for _, _, t, _ in msgs])  # file order
    assert np.all(np.diff(times) >= 0)
    js = np.array([t for _, topic, t, _ in msgs if topic == "/joint_states"])
    np.testing.assert_array_equal(js, np.round(run.trace.time_s * 1e9).astype(np.int64))


def test_schemas_are_foxglove_except_the_two_documented(logged):
    _, _, msgs, _ = logged
    schema_of = {t: s for s, t, _, _ in msgs}
    others = {t: s for t, s in schema_of.items() if not s.startswith("foxglove.")}
    assert others == {"/motors": CUSTOM_SCHEMAS[0], "/controller": CUSTOM_SCHEMAS[1]}
    assert schema_of["/joint_states"] == "foxglove.JointStates"
    assert schema_of["/tf"] == "foxglove.FrameTransforms" and schema_of["/arm/scene"] == "foxglove.SceneUpdate"


def test_values_match_the_rollout(logged):
    _, run, msgs, _ = logged
    r = run.trace
    q = np.array([[j.position for j in m.joints] for m in _topic(msgs, "/joint_states")])
    np.testing.assert_array_equal(q, r.q_rad)
    motors = _topic(msgs, "/motors")
    u = np.array([[m.voltage_v for m in s.motors] for s in motors])
    i = np.array([[m.current_a for m in s.motors] for s in motors])
    np.testing.assert_array_equal(u, r.voltage_v)
    np.testing.assert_array_equal(i, r.current_a)
    # eq 9's energy, by hand: the current at the end of each step flowed during it
    assert np.sum(u[:-1] * i[1:]) * 1e-3 == pytest.approx(run.summary["electrical_energy_j"], rel=1e-12)
    ref = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                    for p in _topic(msgs, "/tip/reference")])
    np.testing.assert_allclose(ref, r.ref_m, atol=1e-12)
    sat = np.array([c.any_saturated for c in _topic(msgs, "/controller")])
    np.testing.assert_array_equal(sat, r.saturated.any(axis=1))


def _quat_mul(a, b):
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def test_tf_chain_gives_forward_kinematics(logged):
    """Compose /tf parent->child transforms to world poses; compare with mj_kinematics at the logged q."""
    _, _, msgs, _ = logged
    model, data = load_model(), None
    data = mujoco.MjData(model)
    k = 150
    tf, q = _topic(msgs, "/tf")[k], _topic(msgs, "/joint_states")[k]
    data.qpos[:] = [j.position for j in q.joints]
    mujoco.mj_kinematics(model, data)
    world = {"world": (np.zeros(3), np.array([1.0, 0, 0, 0]))}
    for t in tf.transforms:  # parents come first (body order)
        p, r = world[t.parent_frame_id]
        v, rot = np.zeros(3), np.array([t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z])
        mujoco.mju_rotVecQuat(v, np.array([t.translation.x, t.translation.y, t.translation.z]), r)
        world[t.child_frame_id] = (p + v, _quat_mul(r, rot))
    assert len(tf.transforms) == model.nbody - 1
    for b in range(1, model.nbody):
        p, r = world[model.body(b).name]
        np.testing.assert_allclose(p, data.xpos[b], atol=1e-12)
        assert abs(abs(float(r @ data.xquat[b])) - 1) < 1e-12


def test_scene_and_images(logged):
    _, _, msgs, _ = logged
    scene = _topic(msgs, "/arm/scene")[0]
    assert {e.frame_id for e in scene.entities} >= {"segment2", "segment3", "segment4"}
    assert all(e.frame_locked for e in scene.entities)
    for img in _topic(msgs, "/camera/reach/image/compressed"):
        assert img.format == "jpeg"
        assert iio.imread(io.BytesIO(img.data)).shape == (120, 160, 3)


def test_metadata_record(logged):
    _, _, _, meta = logged
    m = meta["arm4dof"]
    assert m["controller"] == "energy" and m["weights"] == "identity" and m["seed"] == "null"  # no random input
    options = json.loads(m["controller_options"])  # every option that shaped the run, e.g. eq 64's regularisation
    assert options["name"] == "energy" and "regularisation" in options and m["start_rule"]
    assert m["model_sha256"] == model_sha256(load_model())
    motors = json.loads(m["motors"])
    assert len(motors) == 4 and motors[0]["gear"] == 156.0 and m["package_version"]
    images = json.loads(m["images"])  # the settings that shaped the camera images (decoded above: 160 x 120)
    assert images == {"rate_hz": 10.0, "cameras": ["reach", "top"], "width_px": 160, "height_px": 120,
                      "shadows": False, "reflections": False, "multisample": False, "jpeg_quality": 85}
    assert logged[1].provenance["images"] == images  # the run's record (summary.json's provenance) names them too


def test_inspect_prints_counts_and_metrics(logged, capsys):
    path, run, _, _ = logged
    assert main(["inspect", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["counts"]["/joint_states"] == SAMPLES and info["log_time_backwards"] == 0
    assert info["duration_s"] == pytest.approx(0.2)
    assert info["metrics"]["max_tip_error_m"] == pytest.approx(run.trace.tip_error_m.max(), rel=1e-12)
    for key, value in info["metrics"].items():  # the same metrics sink, fed from the log: the same bits
        assert value == run.summary[key], key
    assert main(["inspect", str(path)]) == 0
    text = capsys.readouterr().out
    assert "foxglove.JointStates" in text and "model_sha256" in text and "rms_tip_error_m" in text


def test_gymnasium_wrapper(tmp_path):
    import gymnasium as gym

    import arm4dof  # noqa: F401 - registers Arm4DOF-v0
    from arm4dof.envs.logs.log_summary import run_info
    from arm4dof.envs.gym.record_wrapper import RecordMcap

    env = RecordMcap(gym.make("Arm4DOF-v0"), tmp_path / "ep{episode}.mcap", policy="zero")
    env.reset(seed=7)
    for _ in range(10):
        env.step(np.zeros(4, np.float32))
    env.reset(seed=8)
    env.close()
    first, second = run_info(tmp_path / "ep0.mcap"), run_info(tmp_path / "ep1.mcap")
    assert first["counts"]["/joint_states"] == 11 and second["counts"]["/joint_states"] == 1
    assert first["metadata"]["arm4dof"]["seed"] == "7" and "/controller" not in first["counts"]


def test_gymnasium_wrapper_records_the_envs_mode_reward_and_episode_reach(tmp_path):
    """An episode's log names what shaped it: direct or residual (the base criterion, its options and the
    residual's scale), the reward weights the env scored with, the task and the episode's reach as drawn."""
    import gymnasium as gym

    import arm4dof  # noqa: F401 - registers Arm4DOF-v1
    from arm4dof.envs.logs.log_summary import run_info
    from arm4dof.envs.gym.record_wrapper import RecordMcap

    env = RecordMcap(gym.make("arm4dof:Arm4DOF-v1", task="random", base_controller="velocity", energy_weight=7.0,
                              residual_scale_nm=3.0), tmp_path / "r{episode}.mcap")
    env.reset(seed=3)
    env.step(np.zeros(4, np.float32))
    ep = env.unwrapped.episode
    env.close()
    meta = run_info(tmp_path / "r0.mcap")["metadata"]["arm4dof"]
    options = json.loads(meta["controller_options"])
    assert options["mode"] == "residual" and options["action"] == "torque correction"
    assert options["base_controller"] == "velocity" and options["residual_scale_nm"] == 3.0
    assert options["base_controller_options"]["name"] == "velocity" and options["base_controller_options"]["kx"] == 50.0
    assert options["reward_weights"] == {"tracking_per_m": 1000.0, "energy_per_j": 7.0, "effort": 0.0}
    assert options["task"] == "random"
    reach = options["episode"]
    assert reach["start_m"] == list(ep.start_m) and reach["end_m"] == list(ep.end_m)
    assert reach["duration_s"] == ep.duration_s and reach["steps"] == ep.n_steps
    direct = RecordMcap(gym.make("arm4dof:Arm4DOF-v1"), tmp_path / "d{episode}.mcap")
    direct.reset(seed=1)
    direct.close()
    options = json.loads(run_info(tmp_path / "d0.mcap")["metadata"]["arm4dof"]["controller_options"])
    assert options["mode"] == "direct" and options["action"] == "voltage" and "base_controller" not in options
    assert options["reward_weights"] == {"tracking_per_m": 5.0, "energy_per_j": 0.0, "effort": 0.01}


def test_gymnasium_wrapper_keeps_every_episode_and_checks_its_arguments_up_front(tmp_path):
    """A path without {episode} gets the index before its suffix (as RecordVideo names its files), so a second
    episode does not overwrite the first; a bad pattern, recorder keyword or directory is a typed error at once."""
    import gymnasium as gym

    import arm4dof  # noqa: F401 - registers the envs
    from arm4dof.envs.gym.record_wrapper import RecordMcap
    from arm4dof.envs.logs.log_summary import run_info
    from arm4dof.errors import Arm4dofError, OutputFileError, UsageError

    env = RecordMcap(gym.make("arm4dof:Arm4DOF-v1", max_episode_steps=5), tmp_path / "rec.mcap")
    for seed in (3, 4):
        env.reset(seed=seed)
        for _ in range(5):
            env.step(np.zeros(4, np.float32))
    env.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec-episode-0.mcap", "rec-episode-1.mcap"]
    assert [run_info(tmp_path / f"rec-episode-{i}.mcap")["metadata"]["arm4dof"]["seed"] for i in (0, 1)] == ["3", "4"]
    for kwargs, error, said in (({"path_pattern": tmp_path / "x{bogus}.mcap"}, UsageError, "got {bogus}"),
                                ({"path_pattern": tmp_path / "x{.mcap"}, UsageError, "literal brace"),
                                ({"path_pattern": tmp_path, }, UsageError, "is a directory"),
                                ({"path_pattern": tmp_path / "x.mcap", "image_hz": 5}, UsageError,
                                 "image_hz is not a recorder option; allowed: cameras"),
                                ({"path_pattern": tmp_path / "x.mcap", "site": "H"}, UsageError, "sets the recorder's site"),
                                ({"path_pattern": tmp_path / "no" / "x.mcap"}, OutputFileError, "No such file")):
        with pytest.raises(error, match=said) as raised:
            RecordMcap(gym.make("arm4dof:Arm4DOF-v1"), **kwargs)
        assert isinstance(raised.value, Arm4dofError) and "\n" not in str(raised.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec-episode-0.mcap", "rec-episode-1.mcap"]  # none made


def test_the_images_are_drawn_with_the_multisampling_the_metadata_names(logged):
    """Multisampling changes the pixels (so it can be checked), and the log's first reach-camera image is the
    one-sample-per-pixel render its metadata says (``multisample: false``), not the anti-aliased one."""
    from arm4dof.envs.render.offscreen import OffscreenRenderer

    _, run, msgs, meta = logged
    assert json.loads(meta["arm4dof"]["images"])["multisample"] is False
    model = load_model()
    assert model.vis.quality.offsamples > 0  # the anti-aliased render really has several samples
    data = mujoco.MjData(model)
    data.qpos[:] = run.trace.q_rad[0]
    mujoco.mj_forward(model, data)
    drawn = {}
    for multisample in (True, False):
        renderer = OffscreenRenderer(model, width=160, height=120, camera="reach", shadows=False,
                                     multisample=multisample)
        drawn[multisample] = renderer.render(data).astype(float)
        renderer.close()
    edges = np.abs(drawn[True] - drawn[False]).max(axis=2) > 24  # the pixels anti-aliasing changes
    assert edges.sum() >= 10, edges.sum()
    logged_image = iio.imread(io.BytesIO(_topic(msgs, "/camera/reach/image/compressed")[0].data)).astype(float)
    off, on = (np.abs(logged_image - _jpeg(drawn[m], quality=85)).max() for m in (False, True))
    assert off <= 1 < on, (off, on)  # the same JPEG encoder on the same pixels (1: decoder rounding)


def _jpeg(rgb, *, quality: int):
    """``rgb`` through JPEG at ``quality`` (Pillow's encoder, as the recorder's), decoded."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb.astype(np.uint8)).save(buf, "JPEG", quality=quality)
    return iio.imread(io.BytesIO(buf.getvalue())).astype(float)


def test_every_message_carries_its_own_sample(logged):
    """The recorder refills one message per topic: each decoded message still holds its own instant
    (stamp = log time) and its own values, none left over from the sample before."""
    _, run, msgs, _ = logged
    r = run.trace
    for _, topic, log_ns, d in msgs:
        if topic == "/tf":
            assert all(t.timestamp.ToNanoseconds() == log_ns for t in d.transforms)
        elif topic in PER_STEP:
            assert d.timestamp.ToNanoseconds() == log_ns, topic
    assert all([j.name for j in m.joints] == ["q1", "q2", "q3", "q4"] for m in _topic(msgs, "/joint_states"))
    ctrl = _topic(msgs, "/controller")
    np.testing.assert_array_equal(np.array([list(c.saturated) for c in ctrl]), r.saturated)
    motors = _topic(msgs, "/motors")
    power = np.array([[m.electrical_power_w for m in s.motors] for s in motors])
    np.testing.assert_array_equal(power, r.voltage_v * r.current_a)


def test_a_refilled_message_is_the_message_built_anew() -> None:
    """Each builder's message refilled in place serialises to the bytes of the same message built anew,
    after a sample with other values (other saturation flags, an orientation, then none)."""
    from arm4dof.envs.logs import foxglove as fx

    model, rng = load_model(), np.random.default_rng(5)
    data = mujoco.MjData(model)
    names, body = ["q1", "q2", "q3", "q4"], fx.body_names(model)

    def sample(t, saturated):
        v = {k: rng.normal(size=4) for k in ("q_rad", "qd_rad_s", "torque_nm", "voltage_v", "current_a")}
        return fx.StepSample(time_s=t, tip_m=rng.normal(size=3), ref_m=rng.normal(size=3),
                             tip_quat=rng.normal(size=4), criterion=float(rng.normal()),
                             damping=float(rng.uniform() > 0.5), saturated=saturated, **v)

    def build(s, msgs):
        data.qpos[:] = s.q_rad
        mujoco.mj_kinematics(model, data)
        return [fx.joint_states(names, s, s.torque_nm, msgs[0]), fx.motor_states(names, s, msgs[1]),
                fx.controller_state("energy", s, msgs[2]), fx.tip_pose(s.time_s, s.tip_m, s.tip_quat, msgs[3]),
                fx.tip_pose(s.time_s, s.ref_m, None, msgs[4]), fx.frame_transforms(model, data, body, s.time_s, msgs[5])]

    kept = build(sample(0.001, np.array([True, False, True, True])), [None] * 6)
    for s in (sample(1234.5678915, None), sample(0.0, np.array([False, True, False, False]))):
        refilled = [m.SerializeToString() for m in build(s, kept)]
        fresh = [m.SerializeToString() for m in build(s, [None] * 6)]
        assert refilled == fresh
    assert kept[4].pose.orientation.w == 1.0 and kept[4].pose.orientation.x == 0.0  # the reference: no orientation


def test_an_image_rate_above_the_physics_rate_is_refused(tmp_path, capsys) -> None:
    """At most one image per physics step: above 1/h the metadata's rate_hz would not be what was logged."""
    from arm4dof.envs.logs.recorder import Recorder
    from arm4dof.errors import UsageError

    model = load_model()
    model.opt.timestep = 0.002  # 500 Hz physics: the limit follows the model's h
    with pytest.raises(UsageError, match=r"image_rate_hz.*600.*500 Hz"):
        Recorder(tmp_path / "a.mcap", model, image_rate_hz=600.0)
    assert not (tmp_path / "a.mcap").exists()  # refused before the file is opened
    path = tmp_path / "b.mcap"
    assert main(["run", "--controller", "velocity", "--duration-s", "0.01", "--mcap", str(path),
                 "--image-hz", "1e9"]) == 2
    err = capsys.readouterr().err
    assert "--image-hz" in err and "1e+09" in err and "1000 Hz" in err and "Traceback" not in err, err
    assert not path.exists()
