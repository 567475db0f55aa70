"""Arm4DOF-v1: defaults and v5 conventions, tasks, the residual mode against ``arm4dof run``, the batched env."""

from __future__ import annotations

import os
import warnings

import gymnasium as gym
import numpy as np
import pytest

import arm4dof  # noqa: F401 - registers the ids
from arm4dof.controllers.errors import ControllerInputError
from arm4dof.envs.gym.arm_env import ActionError
from arm4dof.envs.gym.arm_env_v1 import NoDisplayError
from arm4dof.envs.gym.registration import V1_MAX_EPISODE_STEPS
from arm4dof.errors import UsageError
from arm4dof.experiments.reach import run_reach

ID = "arm4dof:Arm4DOF-v1"


def _run(env: gym.Env, actions, n: int):
    out = []
    for k in range(n):
        out.append(env.step(actions(k)))
    return out


def test_defaults_follow_the_v5_conventions() -> None:
    env = gym.make(ID)
    assert env.spec.max_episode_steps == V1_MAX_EPISODE_STEPS == 200
    box = env.action_space
    assert box.dtype == np.float32 and (box.low == -1).all() and (box.high == 1).all()
    assert np.isinf(env.observation_space.low).all() and np.isinf(env.observation_space.high).all()
    assert env.unwrapped.dt == 0.01 and env.unwrapped.model.opt.timestep == 0.001  # 100 Hz control, 1 kHz physics
    assert env.metadata["render_fps"] == 100
    assert "Version History" in type(env.unwrapped).__doc__ and "v1:" in type(env.unwrapped).__doc__
    obs, info = env.reset(seed=0)
    assert obs.shape == (31,) and env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs[27:30], np.array([1.2, 0.6, 1.1]) - obs[12:15])  # goal xk - x
    assert info["goal_error_m"] == pytest.approx(np.linalg.norm(obs[27:30]))


def test_time_limit_truncates_and_the_env_does_not() -> None:
    for limit in (200, 250):
        env = gym.make(ID, max_episode_steps=limit)
        env.reset(seed=0)
        steps = _run(env, lambda k: np.zeros(4), limit)
        assert [s[3] for s in steps] == [False] * (limit - 1) + [True]
        assert not any(s[2] for s in steps)


def test_direct_action_is_the_scaled_voltage() -> None:
    env = gym.make(ID).unwrapped
    env.reset(seed=0)
    env.step(np.array([0.5, -0.25, 0.0, 1.5]))  # 1.5 is clipped to 1
    np.testing.assert_array_equal(env.data.ctrl, [24.0, -12.0, 0.0, 48.0])


@pytest.mark.parametrize("name", ["velocity", "energy"])
def test_residual_with_zero_action_is_arm4dof_run_bit_for_bit(name: str) -> None:
    """The independent truth is ``arm4dof run``'s own code path (run_reach), its q(T) and energy."""
    run = run_reach(name)
    env = gym.make(ID, base_controller=name)
    obs, _ = env.reset(seed=3)
    steps = _run(env, lambda k: np.zeros(4), 100)  # T = 1 s at 100 Hz
    q_t = steps[-1][0][:4]
    assert q_t.tolist() == run.q_final_rad
    energy = sum(s[4]["energy_j"] for s in steps)
    assert energy == pytest.approx(run.summary["electrical_energy_j"], rel=1e-12, abs=1e-12)
    assert max(s[4]["tracking_error_m"] for s in steps) <= run.summary["max_tip_error_m"]


def test_residual_action_adds_the_bounded_torque() -> None:
    env = gym.make(ID, base_controller="velocity", residual_scale_nm=2.0).unwrapped
    env.reset(seed=0)
    state, ref = env.rollout.observe()
    base = env.policy.controller(state, ref).torque_cmd_nm
    env.policy.set(env.physical_action([0.5, -1.0, 3.0, 0.0], (4,))[None])  # 3 clipped to 1
    res = env.policy(state, ref)
    np.testing.assert_allclose(res.torque_cmd_nm - base, [[1.0, -2.0, 2.0, 0.0]], rtol=0, atol=1e-12)
    zero = gym.make(ID, base_controller="velocity").unwrapped
    zero.reset(seed=0)
    a = _run(zero, lambda k: np.zeros(4), 30)[-1][0]
    env.reset(seed=0)
    b = _run(env, lambda k: np.full(4, 0.5), 30)[-1][0]
    assert not np.array_equal(a[:4], b[:4])  # the correction acts


def test_random_reaches_are_seedable_reachable_and_in_range() -> None:
    env = gym.make(ID, task="random").unwrapped
    reaches = []
    for seed in (1, 1, 2):
        env.reset(seed=seed)
        r = env.rollout.task.reach
        reaches.append((r.start_m[0].copy(), r.end_m[0].copy(), float(r.duration_s[0])))
    assert all(np.array_equal(a, b) for a, b in zip(reaches[0][:2], reaches[1][:2])) and reaches[0][2] == reaches[1][2]
    assert not np.array_equal(reaches[0][1], reaches[2][1])
    ctl = gym.make(ID, task="random", base_controller="velocity").unwrapped
    for seed in range(6):
        obs, _ = ctl.reset(seed=seed)
        r = ctl.rollout.task.reach
        assert 0.1 <= np.linalg.norm(r.end_m[0] - r.start_m[0]) <= 0.5 and 0.5 <= r.duration_s[0] <= 1.5
        np.testing.assert_allclose(obs[12:15], r.start_m[0], atol=1e-12)  # starts on its reach, at rest
        assert np.abs(obs[4:8]).max() < 0.01  # at rest up to the start rule's xd_ref(-h/2) = -(h/2) xdd_ref(0)
        steps = _run(ctl, lambda k: np.zeros(4), V1_MAX_EPISODE_STEPS)
        assert steps[-1][4]["goal_error_m"] < 1e-3  # the criterion reaches it, so it is reachable



def test_random_reaches_of_the_human_range_arm_start_and_end_inside_its_ranges() -> None:
    """joint_limits="human": the drawn start angles q0 and end pose qk lie inside the joint ranges (a start
    outside one would be thrown back by the limit at the first step), so the criterion still reaches xk."""
    env = gym.make(ID, task="random", joint_limits="human", base_controller="velocity").unwrapped
    low, high = env.model.jnt_range.T
    for seed in range(8):
        obs, _ = env.reset(seed=seed)
        assert np.all((low <= obs[:4]) & (obs[:4] <= high)), (seed, obs[:4])
    reaches = env.reaches
    rng = np.random.default_rng(3)
    for _ in range(20):
        q0, qk, _, _ = reaches.draw_poses(env.robot, env._scratch, rng)
        assert np.all((low <= q0) & (q0 <= high)) and np.all((low <= qk) & (qk <= high)), (q0, qk)



@pytest.mark.parametrize("controller, kwargs", [("geometric", {}), ("extended_jacobian", {"joint_limits": "human"})])
def test_batched_residual_criterion_restarts_its_state_at_an_autoreset(controller, kwargs) -> None:
    """A stateful criterion (the geometric one keeps a joint reference q_r, the extended Jacobian on a limited arm
    its barrier's shift) restarts for the sub-envs an autoreset starts again, so the batched env equals the sync
    one across episodes; the paper's reach without noise repeats."""
    n, limit = 2, 6
    runs = {}
    for mode in ("vector_entry_point", "sync"):
        env = gym.make_vec(ID, n, vectorization_mode=mode, base_controller=controller, max_episode_steps=limit,
                           **kwargs)
        obs = [env.reset(seed=1)[0]]
        for _ in range(2 * limit + 2):
            obs.append(env.step(np.zeros((n, 4)))[0])
        runs[mode] = np.array(obs)
        env.close()
    np.testing.assert_array_equal(runs["vector_entry_point"], runs["sync"])
    np.testing.assert_array_equal(runs["vector_entry_point"][limit + 2], runs["vector_entry_point"][1])  # 2nd episode


def test_batched_v1_equals_sync_and_truncates_at_the_registered_limit() -> None:
    n, steps = 3, V1_MAX_EPISODE_STEPS + 3
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, n, 4))
    envs = [gym.make_vec(ID, n, task="random", vectorization_mode=m) for m in ("vector_entry_point", "sync")]
    outs = []
    for env in envs:
        obs, _ = env.reset(seed=5)
        rows = [(obs, None, None)]
        for a in actions:
            obs, reward, _, truncated, _ = env.step(a)
            rows.append((obs, reward, truncated))
        outs.append(rows)
    for (o1, r1, t1), (o2, r2, t2) in zip(*outs):
        np.testing.assert_array_equal(o1, o2)
        if r1 is not None:
            np.testing.assert_array_equal(r1, r2)
            np.testing.assert_array_equal(t1, t2)
    truncated_at = [k for k, (_, _, t) in enumerate(outs[0]) if t is not None and t.any()]
    assert truncated_at == [V1_MAX_EPISODE_STEPS]


def test_make_vec_max_episode_steps_reaches_the_batched_v0() -> None:
    env = gym.make_vec("arm4dof:Arm4DOF-v0", 2, max_episode_steps=5)
    env.reset(seed=0)
    truncated = [env.step(np.zeros((2, 4)))[3].all() for _ in range(5)]
    assert truncated == [False] * 4 + [True]


def test_bad_arguments_raise_typed_errors() -> None:
    with pytest.raises(UsageError, match="task"):
        gym.make(ID, task="circle")
    with pytest.raises(ControllerInputError, match="unknown controller"):
        gym.make(ID, base_controller="pid")
    with pytest.raises(UsageError, match="camera_name or camera_id"):
        gym.make(ID, camera_name="reach", camera_id=0)
    with pytest.raises(UsageError, match="residual_scale_nm"):
        gym.make(ID, base_controller="velocity", residual_scale_nm=float("nan"))
    env = gym.make(ID, base_controller="velocity")
    env.reset(seed=0)
    with pytest.raises(ActionError):
        env.step(np.array([0.0, np.nan, 0.0, 0.0]))
    with pytest.raises(ActionError):
        env.step(np.zeros(3))
    random = gym.make(ID, task="random")
    with pytest.raises(UsageError, match="reset options must be a dict"):
        random.reset(seed=0, options=[("end_m", (1, 1, 1))])
    obs, _ = random.reset(seed=0, options={"end_m": (1.2, 1.0, 1.0)})  # a given option overrides the draw
    np.testing.assert_allclose(obs[27:30], np.array([1.2, 1.0, 1.0]) - obs[12:15], atol=1e-15)


def test_v5_kwarg_names() -> None:
    env = gym.make(ID, xml_file=None, camera_name="top", width=64, height=48).unwrapped
    assert env._render_args == {"width": 64, "height": 48, "camera": "top"}
    assert gym.make(ID, camera_id=0).unwrapped._render_args["camera"] == 0


def test_human_mode_without_a_display_is_a_clear_error(monkeypatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if os.sys.platform in ("darwin", "win32"):
        pytest.skip("a display always exists there")
    with pytest.raises(NoDisplayError, match="display"):
        gym.make(ID, render_mode="human")


HUMAN_SCRIPT = """
import gymnasium as gym, numpy as np, arm4dof
from arm4dof.envs.gym.arm_env_v1 import NoDisplayError
try:
    env = gym.make("arm4dof:Arm4DOF-v1", render_mode="human")
    env.reset(seed=0)
    env.step(np.zeros(4))
    print("opened")
except NoDisplayError as exc:
    print("refused:", exc)
"""


def test_human_mode_on_an_unreachable_display_is_a_clear_error_not_an_exit(tmp_path) -> None:
    """A stale DISPLAY (SSH): GLFW cannot open it, and MuJoCo's viewer would exit the interpreter."""
    import subprocess
    import sys

    if sys.platform in ("darwin", "win32"):
        pytest.skip("no X11 DISPLAY there")
    env = {**os.environ, "DISPLAY": ":4242", "PYTHONWARNINGS": "ignore"}
    env.pop("WAYLAND_DISPLAY", None)
    done = subprocess.run([sys.executable, "-c", HUMAN_SCRIPT], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("refused: render_mode='human' needs a display (DISPLAY=':4242'"), done.stdout
    assert "GLFW cannot initialise" in done.stdout and "rgb_array" in done.stdout


def test_render_modes_list_human_only_where_a_display_is_usable(monkeypatch) -> None:
    from arm4dof.envs.render import human

    monkeypatch.setattr(human, "_probe", lambda display, wayland: "GLFW cannot initialise: faked")
    monkeypatch.setenv("DISPLAY", ":99")
    assert gym.make(ID).unwrapped.metadata["render_modes"] == ["rgb_array", "depth_array"]
    monkeypatch.setattr(human, "_probe", lambda display, wayland: None)
    assert gym.make(ID).unwrapped.metadata["render_modes"] == ["human", "rgb_array", "depth_array"]


def test_gymnasium_check_env_with_its_render_check_passes_headless(monkeypatch) -> None:
    """The default check_env renders every mode in metadata["render_modes"]: headless, "human" is not listed."""
    from gymnasium.utils.env_checker import check_env

    from arm4dof.envs.render.gl_backend import select_backend
    from arm4dof.errors import GLBackendError

    try:
        select_backend()
    except GLBackendError as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"no OpenGL: {exc}")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if os.sys.platform in ("darwin", "win32"):
        pytest.skip("a display always exists there")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make(ID, width=64, height=48).unwrapped)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 2 and all(any(k in m for m in messages) for k in INF_BOUND_WARNINGS), messages


#: The only warnings Gymnasium's check_env gives on +-inf observation bounds (Reacher-v5 gets the same two).
INF_BOUND_WARNINGS = ("observation space minimum value is -infinity", "observation space maximum value is infinity")


def test_gymnasium_check_env_warns_only_about_the_inf_bounds() -> None:
    """Issue 14 asks for +-inf observation bounds, and Gymnasium 1.x's checker always warns about them."""
    from gymnasium.utils.env_checker import check_env

    for kwargs in ({}, {"task": "random", "base_controller": "velocity"}):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(gym.make(ID, **kwargs).unwrapped, skip_render_check=True)
        messages = [str(w.message) for w in caught]
        assert len(messages) == 2 and all(any(k in m for m in messages) for k in INF_BOUND_WARNINGS), messages


def test_sb3_check_env_has_no_warnings() -> None:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ID).unwrapped, warn=True)


def test_wrappers_work_on_the_defaults() -> None:
    from gymnasium.wrappers import FlattenObservation, NormalizeObservation, RecordEpisodeStatistics, TimeLimit

    env = RecordEpisodeStatistics(NormalizeObservation(FlattenObservation(TimeLimit(gym.make(ID).unwrapped, 7))))
    obs, _ = env.reset(seed=0)
    for k in range(7):
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
    assert truncated and not terminated and info["episode"]["l"] == 7 and obs.shape == (31,)
    assert np.all(np.isfinite(obs)) and np.abs(obs).max() < 10  # normalised


def test_record_video_on_the_defaults(tmp_path) -> None:
    from arm4dof.envs.render.gl_backend import select_backend
    from arm4dof.errors import GLBackendError

    try:
        select_backend()
    except GLBackendError as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"no OpenGL: {exc}")
    pytest.importorskip("moviepy")  # RecordVideo's writer (in the test extra)
    import imageio.v2 as imageio
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gym.make(ID, render_mode="rgb_array", width=160, height=128, max_episode_steps=20),
                      str(tmp_path / "videos"), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros(4))
    env.close()
    reader = imageio.get_reader(next((tmp_path / "videos").glob("*.mp4")))
    assert round(reader.get_meta_data()["fps"]) == 100  # the control rate, not 1 kHz
    assert reader.count_frames() == 21  # the reset frame and one per 10 ms step


def test_v1_pickles_with_its_own_kwargs() -> None:
    import pickle

    env = gym.make(ID, task="random", base_controller="velocity", residual_scale_nm=3.0).unwrapped
    clone = pickle.loads(pickle.dumps(env))
    assert clone.task_name == "random" and clone.residual_scale_nm == 3.0 and clone.base_controller == "velocity"
    assert clone.bump_m == (0.0, 0.0, 0.0) and clone.observation_space == env.observation_space


def test_train_without_the_rl_extra_is_a_usage_error(capsys) -> None:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("the rl extra is installed here")
    from arm4dof.experiments.cli import main

    assert main(["train", "--steps", "10"]) == 2
    assert "pip install 'arm4dof[rl]'" in capsys.readouterr().err


def test_human_mode_syncs_mujocos_viewer_every_step(monkeypatch) -> None:
    """With a display, render_mode="human" opens ``mujoco.viewer.launch_passive`` on the env's data (faked here:
    no window can open in the test) and shows every step."""
    import contextlib

    import mujoco.viewer

    opened = []

    class Handle:
        cam = mujoco.MjvCamera()
        syncs = 0

        def lock(self):
            return contextlib.nullcontext()

        def sync(self):
            Handle.syncs += 1

        def close(self):
            opened.append("closed")

    def launch(model, data, **kwargs):
        opened.append((model, data, kwargs))
        return Handle()

    from arm4dof.envs.render import human

    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(human, "_probe", lambda display, wayland: None)  # the display "works"
    monkeypatch.setattr(mujoco.viewer, "launch_passive", launch)
    env = gym.make(ID, render_mode="human", camera_name="top")
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(4))
    base = env.unwrapped
    assert opened[0][0] is base.model and opened[0][1] is base.data and Handle.syncs == 3
    assert Handle.cam.fixedcamid == mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_CAMERA, "top")
    env.close()
    assert opened[-1] == "closed"
