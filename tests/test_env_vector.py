"""Vectorised Arm4DOF-v0: sync, async and the mujoco.batch-backed env agree bit for bit."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv

from arm4dof import controllers
import arm4dof  # noqa: F401 - registers Arm4DOF-v0
from arm4dof.controllers import Robot
from arm4dof.envs.gym.batched import BatchedArm4DOFEnv
from arm4dof.envs.gym.policy import ControllerPolicy

N = 3
# 25-step episodes, so 80 steps cross three autoresets; noise makes every sub-env differ.
KW = dict(duration_s=0.02, settle_s=0.005, reset_noise_scale=0.02, energy_weight=1.0, effort_weight=0.1)


def _rollout(env: gym.vector.VectorEnv, actions: np.ndarray, seed: int = 11) -> tuple:
    obs, _ = env.reset(seed=seed)
    all_obs, rewards, truncs = [obs], [], []
    for a in actions:
        obs, reward, _, trunc, _ = env.step(a)
        all_obs.append(obs)
        rewards.append(reward)
        truncs.append(trunc)
    env.close()
    return np.array(all_obs), np.array(rewards), np.array(truncs)


def test_make_vec_default_is_the_batched_env() -> None:
    env = gym.make_vec("Arm4DOF-v0", 2)
    assert isinstance(env, BatchedArm4DOFEnv)
    env.close()


def test_three_vector_modes_agree() -> None:
    actions = np.random.default_rng(0).uniform(-60, 60, (80, N, 4))  # some out of range: clipped
    results = {}
    for mode in ("sync", "async", "vector_entry_point"):
        env = gym.make_vec("Arm4DOF-v0", N, vectorization_mode=mode, **KW)
        expected = {"sync": SyncVectorEnv, "async": AsyncVectorEnv, "vector_entry_point": BatchedArm4DOFEnv}
        assert isinstance(env, expected[mode])
        results[mode] = _rollout(env, actions)
    obs, rew, trunc = results["sync"]
    assert trunc.sum() == 3 * N  # the autoresets really happened
    assert not np.array_equal(obs[:, 0], obs[:, 1])
    for mode in ("async", "vector_entry_point"):
        np.testing.assert_array_equal(results[mode][0], obs, err_msg=mode)
        np.testing.assert_array_equal(results[mode][2], trunc, err_msg=mode)
        np.testing.assert_allclose(results[mode][1], rew, rtol=1e-12, atol=1e-15, err_msg=mode)


def test_batched_reset_mask_and_seed_list() -> None:
    env = BatchedArm4DOFEnv(2, **KW)
    single = gym.make("Arm4DOF-v0", **KW)
    obs, _ = env.reset(seed=[5, 9])
    assert np.array_equal(obs[1], single.reset(seed=9)[0])
    env.step(np.zeros((2, 4)))
    obs2, _ = env.reset(seed=[None, 5], options={"reset_mask": np.array([False, True])})
    assert np.array_equal(obs2[1], single.reset(seed=5)[0]) and not np.array_equal(obs2[0], obs[0])


@pytest.mark.parametrize("seed, said", [("a", "got 'a'"), ([1], "got 1 seeds"), (True, "got True"),
                                         (-1, "got -1"), ([1, "x"], "got 'x'"), ([3, -2], "got -2")])
def test_batched_bad_seeds_are_named(seed, said) -> None:
    """A seed that is not None, an int >= 0 or a list of one per env is refused naming what was given (it said
    "got 1" for "a", or left Gymnasium's own error for -1)."""
    from arm4dof.errors import UsageError

    with pytest.raises(UsageError, match=said):
        BatchedArm4DOFEnv(2).reset(seed=seed)


def test_batched_seeds_may_be_numpy_ints() -> None:
    """A list of seeds holding numpy integers seeds each env as the same Python ints do."""
    a, _ = BatchedArm4DOFEnv(3, **KW).reset(seed=[1, None, np.int32(2)])
    b, _ = BatchedArm4DOFEnv(3, **KW).reset(seed=[1, None, 2])
    assert np.array_equal(a[[0, 2]], b[[0, 2]])


def test_batched_bad_actions() -> None:
    env = BatchedArm4DOFEnv(2)
    env.reset(seed=0)
    for bad in (np.zeros((3, 4)), np.zeros(4), np.full((2, 4), np.nan), np.full((2, 4), -np.inf)):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)


def test_batched_divergence_truncates_only_that_env(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to ./MUJOCO_LOG.TXT
    env = BatchedArm4DOFEnv(3)
    env.reset(seed=0)
    env.stepper.fields["qvel"][1] = 1e12
    obs, _, term, trunc, info = env.step(np.zeros((3, 4)))
    assert trunc.tolist() == [False, True, False] and not term.any()
    assert info["diverged"].tolist() == [False, True, False]
    assert np.all(np.isfinite(obs))
    obs, _, _, trunc, _ = env.step(np.zeros((3, 4)))  # next step: autoreset of env 1
    assert not trunc.any()


def test_batched_controller_policy_tracks_within_1_mm() -> None:
    env = BatchedArm4DOFEnv(4)
    policy = ControllerPolicy(controllers.make("velocity", Robot(env.model)))
    obs, _ = env.reset(seed=0)
    worst = 0.0
    for _ in range(1000):
        obs, _, _, trunc, info = env.step(policy(obs))
        worst = max(worst, info["tracking_error_m"].max())
    assert trunc.all() and worst < 1e-3


def test_batched_torque_mode_matches_single_env() -> None:
    tau = np.array([[2.0, -15.0, 8.0, 1.0], [0.0, 10.0, -5.0, 0.5]])
    env = BatchedArm4DOFEnv(2, action="torque")
    single = gym.make("Arm4DOF-v0", action="torque")
    obs_b, _ = env.reset(seed=1)
    for i in range(2):
        single.reset(seed=1 + i)
        for _ in range(5):
            obs_s, *_ = single.step(tau[i])
        if i == 0:
            for _ in range(5):
                obs_b, *_ = env.step(tau)
        # J and M come from cdof in the batch and from mj_jacSite/mj_fullM here: equal to rounding.
        np.testing.assert_allclose(obs_b[i], obs_s, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("env_id", ["Arm4DOF-v0", "Arm4DOF-v1"])
def test_batched_reset_info_has_the_sync_env_keys_and_values(env_id) -> None:
    """The batched env's reset info is the sync env's (the single env's reset info, stacked): same keys, same values."""
    kw = dict(reset_noise_scale=0.02) if env_id.endswith("v1") else KW
    batched, sync = (gym.make_vec(env_id, N, vectorization_mode=m, **kw) for m in ("vector_entry_point", "sync"))
    (_, info_b), (_, info_s) = batched.reset(seed=4), sync.reset(seed=4)
    assert sorted(info_b) == sorted(info_s)
    for key in info_s:
        np.testing.assert_allclose(np.asarray(info_b[key], dtype=float), np.asarray(info_s[key], dtype=float),
                                   rtol=0, atol=1e-12, err_msg=key)
    batched.close(), sync.close()
