"""Arm4DOF-v0 as a single environment: registration, API, determinism, actions, reward, episode end."""

from __future__ import annotations

import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.envs.mujoco.utils import check_mujoco_reset_state
from gymnasium.utils.env_checker import check_env

from arm4dof import controllers
import arm4dof  # noqa: F401 - registers Arm4DOF-v0
from arm4dof.controllers import Robot
from arm4dof.envs.gym.arm_env import Arm4DOFEnv
from arm4dof.envs.gym.policy import ControllerPolicy
from arm4dof.envs.render.gl_backend import select_backend
from arm4dof.errors import GLBackendError
from arm4dof.envs.gym.task import observation_slices
from arm4dof.envs.core.trajectory import HumanLikeReach

ROOT = Path(__file__).resolve().parents[1]
SL = observation_slices(4, 4)
INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION


def _gl_works() -> bool:
    try:
        select_backend()
        return True
    except GLBackendError:
        return False


def _state(env: gym.Env) -> np.ndarray:
    u = env.unwrapped
    out = np.empty(mujoco.mj_stateSize(u.model, INTEGRATION))
    mujoco.mj_getState(u.model, u.data, out, INTEGRATION)
    return out


def test_make_without_prior_import_beside_a_users_envs_folder(tmp_path) -> None:
    """``arm4dof:Arm4DOF-v0`` works from a directory whose own ``envs/`` would shadow a top-level one."""
    (tmp_path / "envs").mkdir()
    (tmp_path / "envs" / "__init__.py").write_text("USERS_OWN = True\n")
    code = ("import gymnasium, sys; assert 'arm4dof' not in sys.modules; "
            "e = gymnasium.make('arm4dof:Arm4DOF-v0'); o, _ = e.reset(seed=0); print(o.shape); "
            "import envs; assert envs.USERS_OWN")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(24,)"


def _check_env_warnings(**kwargs) -> list[str]:
    env = gym.make("Arm4DOF-v0", **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=not _gl_works())
    env.close()
    return [str(w.message) for w in caught]


def test_check_env_normalized_action_has_no_warnings() -> None:
    assert _check_env_warnings(normalize_action=True) == []


def test_check_env_voltage_action_warns_only_about_the_unnormalised_box() -> None:
    # The spec's action box is the ctrlrange (+-48 V), which Gymnasium's checker always flags.
    caught = _check_env_warnings()
    assert len(caught) == 1 and "symmetric and normalized space" in caught[0]


def test_same_seed_gives_bit_identical_episodes() -> None:
    env = gym.make("Arm4DOF-v0", reset_noise_scale=0.02)
    check_mujoco_reset_state(env, seed=7)
    actions = np.random.default_rng(1).uniform(-48, 48, (40, 4))
    runs = []
    for seed in (5, 5, 6):
        env.reset(seed=seed)
        states = [_state(env)]
        for a in actions:
            env.step(a)
            states.append(_state(env))
        runs.append(np.array(states))
    assert np.array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0][0], runs[2][0])


def test_observation_layout_matches_data_and_reference() -> None:
    env = gym.make("Arm4DOF-v0", frame_skip=2, duration_s=0.5)
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(np.full(4, 10.0))
    d = env.unwrapped.data
    assert np.array_equal(obs[SL["q_rad"]], d.qpos) and np.array_equal(obs[SL["qd_rad_s"]], d.qvel)
    assert np.array_equal(obs[SL["current_a"]], d.act)
    mujoco.mj_kinematics(env.unwrapped.model, d)  # independent: fresh kinematics of the new qpos
    np.testing.assert_array_equal(obs[SL["tip_m"]], d.site_xpos[0])
    x, xd, xdd = HumanLikeReach(duration_s=0.5)(10 * 0.002)
    np.testing.assert_allclose(obs[15:], np.concatenate([x, xd, xdd]), rtol=1e-13, atol=1e-13)
    assert env.metadata["render_fps"] == 500


@pytest.mark.parametrize("bad", [[np.nan, 0, 0, 0], [0, np.inf, 0, 0], [0, 0, 0], [[0, 0, 0, 0]], "abcd"])
def test_bad_actions_raise_value_error(bad) -> None:
    env = gym.make("Arm4DOF-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


def test_out_of_range_action_is_clipped() -> None:
    env = gym.make("Arm4DOF-v0").unwrapped
    env.reset(seed=0)
    big, *_ = env.step([1e3, -1e3, 60.0, 0.0])
    assert np.array_equal(env.data.ctrl, [48.0, -48.0, 48.0, 0.0])
    env.reset(seed=0)
    edge, *_ = env.step([48.0, -48.0, 48.0, 0.0])
    assert np.array_equal(big, edge)


def test_torque_action_applies_that_torque() -> None:
    env = gym.make("Arm4DOF-v0", action="torque").unwrapped
    env.reset(seed=0)
    tau = np.array([3.0, -20.0, 10.0, 1.5])
    env.step(tau)
    # qfrc_actuator of the step just taken is N K i+ (eqs 10-11), i+ the new current.
    np.testing.assert_allclose(env.data.qfrc_actuator, tau, rtol=1e-9)


def test_reward_terms_and_power() -> None:
    env = gym.make("Arm4DOF-v0", energy_weight=2.0, effort_weight=0.5).unwrapped
    env.reset(seed=0)
    u = np.array([10.0, -5.0, 2.0, 0.0])
    obs, reward, term, trunc, info = env.step(u)
    applied = np.clip(obs[SL["current_a"]], -5.0, 5.0)  # the winding current (10 V: 8.6 A) past the limit
    assert np.abs(obs[SL["current_a"]]).max() > 5.0
    power = float(u @ applied)  # P = sum u i (eq 9), with the current the motors apply
    assert info["electrical_power_w"] == pytest.approx(power, rel=1e-12)
    assert info["reward_energy"] == pytest.approx(-2.0 * power * 1e-3, rel=1e-12)
    assert info["reward_effort"] == pytest.approx(-0.5 * np.sum((u / 48) ** 2), rel=1e-12)
    err = np.linalg.norm(obs[SL["x_ref_m"]] - obs[SL["tip_m"]])
    assert info["reward_tracking"] == pytest.approx(-err, rel=1e-12)
    assert reward == pytest.approx(info["reward_tracking"] + info["reward_energy"] + info["reward_effort"])
    assert not term and not trunc and info["warnings"] == () and not info["diverged"]


def test_episode_ends_at_duration_plus_settle() -> None:
    env = gym.make("Arm4DOF-v0", frame_skip=4, duration_s=0.1, settle_s=0.02)
    env.reset(seed=0)
    done = [env.step(np.zeros(4))[3] for _ in range(30)]
    assert done == [False] * 29 + [True]
    _, info = env.reset(options={"duration_s": 0.2, "settle_s": 0.0})
    assert info["n_steps"] == 50


def test_divergence_truncates_with_flag(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to ./MUJOCO_LOG.TXT
    env = gym.make("Arm4DOF-v0").unwrapped
    env.reset(seed=0)
    env.data.qvel[:] = 1e12
    obs, _, term, trunc, info = env.step(np.zeros(4))
    assert trunc and not term and info["diverged"] and "mjWARN_BADQVEL" in info["warnings"]
    assert np.all(np.isfinite(obs))
    assert env.step(np.zeros(4))[4]["warnings"] == ()  # reported once, in the step that raised it


def test_reset_options() -> None:
    env = gym.make("Arm4DOF-v0").unwrapped
    obs, _ = env.reset(options={"start_m": [0.5, 1.5, 0.8], "end_m": [1.0, 1.0, 0.5], "duration_s": 2.0})
    np.testing.assert_allclose(obs[SL["tip_m"]], [0.5, 1.5, 0.8], atol=1e-9)  # inverse kinematics
    ref_xd = HumanLikeReach([0.5, 1.5, 0.8], [1.0, 1.0, 0.5], 2.0)(0.0)[1]
    np.testing.assert_allclose(obs[SL["xd_ref_m_s"]], ref_xd)
    obs, _ = env.reset(options={"q0_rad": [0.1, 0.2, 0.3, 0.4], "qd0_rad_s": [0, 0, 0, 0]})
    assert np.array_equal(obs[:8], [0.1, 0.2, 0.3, 0.4, 0, 0, 0, 0])
    for bad in ({"colour": 1}, {"start_m": [9.0, 0, 0]}, {"duration_s": -1.0}, {"noise": -1.0}):
        with pytest.raises(ValueError):
            env.reset(options=bad)


def test_constructor_validates_options() -> None:
    for kwargs in ({"frame_skip": 0}, {"action": "current"}, {"render_mode": "human"}, {"camera": "nope"},
                   {"tracking_weight": -1.0}, {"width": 10_000}):
        with pytest.raises(ValueError):
            Arm4DOFEnv(**kwargs)


def test_pickle_round_trip() -> None:
    env = gym.make("Arm4DOF-v0", frame_skip=3, reset_noise_scale=0.01).unwrapped
    clone = pickle.loads(pickle.dumps(env))
    assert clone.frame_skip == 3
    assert np.array_equal(env.reset(seed=4)[0], clone.reset(seed=4)[0])


@pytest.mark.parametrize("name", ["velocity", "acceleration"])
def test_controller_policy_tracks_within_1_mm(name: str) -> None:
    env = gym.make("Arm4DOF-v0")
    policy = ControllerPolicy(controllers.make(name, Robot(env.unwrapped.model)))
    obs, _ = env.reset(seed=0)
    policy.reset()
    errors, trunc = [], False
    while not trunc:
        obs, _, _, trunc, info = env.step(policy(obs))
        errors.append(info["tracking_error_m"])
    assert len(errors) == 1000 and max(errors) < 1e-3
    np.testing.assert_allclose(obs[SL["tip_m"]], HumanLikeReach()(1.0)[0], atol=1e-3)  # reached xk
