"""Edges of the Gymnasium envs: the order of calls, reset options of the wrong type, episode lengths."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ClosedEnvironmentError, ResetNeeded

import arm4dof  # noqa: F401 - registers Arm4DOF-v0
from arm4dof.envs.gym.arm_env import ActionError, Arm4DOFEnv
from arm4dof.envs.gym.batched import BatchedArm4DOFEnv
from arm4dof.errors import UsageError

KW = dict(duration_s=0.01)


@pytest.mark.parametrize("make", [lambda: BatchedArm4DOFEnv(2, **KW),
                                  lambda: gym.make_vec("Arm4DOF-v0", 2, vectorization_mode="vector_entry_point", **KW)],
                         ids=["class", "make_vec"])
def test_batched_step_before_reset_raises_reset_needed(make) -> None:
    env = make()
    with pytest.raises(ResetNeeded, match="reset"):
        env.step(np.zeros((2, 4)))
    env.reset(seed=0, options={"reset_mask": np.array([True, False])})
    with pytest.raises(ResetNeeded, match=r"\[1\]"):  # sub-environment 1 was never reset
        env.step(np.zeros((2, 4)))
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros((2, 4)))
    assert obs.shape == (2, 24)
    env.close()
    for call in (lambda: env.step(np.zeros((2, 4))), env.reset):
        with pytest.raises(ClosedEnvironmentError, match="closed"):
            call()


def test_single_env_step_before_reset_raises_reset_needed() -> None:
    env = gym.make("Arm4DOF-v0", **KW)
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(4))
    with pytest.raises(ResetNeeded):  # the class itself, without Gymnasium's OrderEnforcing
        Arm4DOFEnv(**KW).step(np.zeros(4))


def test_a_failed_first_reset_leaves_the_env_needing_a_reset_then_working() -> None:
    """Gymnasium's OrderEnforcing and PassiveEnvChecker both count a reset that raised as done; the
    env itself refuses to step until a reset succeeds, and the registered env has no passive checker
    to be left broken (with it, the step after the good reset raised TypeError). A later failed
    reset leaves the running episode as it was (``test_core_edges``)."""
    env = gym.make("Arm4DOF-v0", **KW)
    with pytest.raises(UsageError, match="reset options"):
        env.reset(options="abc")
    with pytest.raises(ResetNeeded, match="no reset has succeeded"):
        env.step(np.zeros(4))
    env.reset(seed=0)
    for _ in range(3):
        obs, reward, *_ = env.step(np.zeros(4))
    assert obs.shape == (24,) and np.isfinite(reward)


def test_the_single_env_refuses_step_reset_and_set_state_after_close() -> None:
    env = gym.make("Arm4DOF-v0", **KW)
    env.reset(seed=0)
    env.close()
    env.close()  # idempotent
    for call in (lambda: env.step(np.zeros(4)), env.reset, lambda: env.unwrapped.set_state(np.zeros(4), np.zeros(4))):
        with pytest.raises(ClosedEnvironmentError, match="closed"):
            call()


@pytest.mark.parametrize("bad", ["abc", 5, ["start_m"], ("duration_s", 1.0)], ids=repr)
def test_reset_options_that_are_not_a_mapping_are_named(bad) -> None:
    single, batched = Arm4DOFEnv(**KW), BatchedArm4DOFEnv(2, **KW)
    for env in (single, batched):
        with pytest.raises(UsageError, match=r"reset options must be a dict.*got " + type(bad).__name__):
            env.reset(options=bad)
    batched.close()


@pytest.mark.parametrize("kwargs, message", [
    ({"duration_s": 1e-5}, "duration_s must be at least one physics step"),
    ({"duration_s": 1e12}, "duration_s \\+ settle_s"),
    ({"settle_s": 1e12}, "duration_s \\+ settle_s"),
    ({"duration_s": float("inf")}, "duration_s must be finite"),
])
def test_episode_lengths_outside_one_step_to_the_step_limit_are_refused(kwargs, message) -> None:
    with pytest.raises(UsageError, match=message):
        Arm4DOFEnv(**kwargs)
    env = Arm4DOFEnv(**KW)
    with pytest.raises(UsageError, match=message):
        env.reset(options=kwargs)
    with pytest.raises(UsageError, match=message):
        BatchedArm4DOFEnv(2, **kwargs)


def test_a_non_finite_action_error_is_short_whatever_the_batch_size() -> None:
    """The message counts the bad entries and names the first five, not all of them (nor the array)."""
    env = gym.make_vec("arm4dof:Arm4DOF-v1", 1024)
    env.reset(seed=0)
    bad = np.zeros((1024, 4))
    bad[3, 1], bad[1000:, :] = np.inf, np.nan
    with pytest.raises(ActionError) as info:
        env.step(bad)
    message = str(info.value)
    assert len(message) < 300, message
    assert "97 of 4096" in message and "[3, 1]" in message and "[1000, 0]" in message
    assert "[1023, 3]" not in message  # past the first five
    env.close()
    single = Arm4DOFEnv(**KW)
    single.reset(seed=0)
    with pytest.raises(ActionError, match=r"1 of 4 entries, at \[2\]=nan$"):
        single.step(np.array([0.0, 0.0, np.nan, 0.0]))


@pytest.mark.parametrize("bad, dtype", [(np.array([0.0, 1j, 0.0, 0.0]), "complex128"),
                                        (np.array([True, False, True, False]), "bool"),
                                        ([True, False, True, False], "bool"),
                                        (np.array(["1", "0", "0", "0"]), "<U1")], ids=str)
def test_complex_bool_and_text_actions_are_refused_naming_the_dtype(bad, dtype) -> None:
    env = Arm4DOFEnv(**KW)
    env.reset(seed=0)
    with pytest.raises(ActionError, match=f"real numbers.*{dtype}"):
        env.step(bad)
    for fine in (np.zeros(4, np.float32), np.zeros(4, np.int64), [0, 0.0, 0, 0], np.zeros(4).astype(">f8")):
        env.step(fine)  # every real dtype is still taken


@pytest.mark.parametrize("copy_env", [copy.deepcopy, lambda env: pickle.loads(pickle.dumps(env))],
                         ids=["deepcopy", "pickle"])
@pytest.mark.parametrize("env_id", ["arm4dof:Arm4DOF-v0", "arm4dof:Arm4DOF-v1"])
def test_a_copied_env_starts_unreset_and_says_so(copy_env, env_id) -> None:
    env = gym.make(env_id, **(KW if env_id.endswith("v0") else {})).unwrapped
    env.reset(seed=0)
    env.step(np.zeros(4))
    clone = copy_env(env)
    with pytest.raises(ResetNeeded, match=r"call reset\(\).*copied or unpickled environment starts un-reset"):
        clone.step(np.zeros(4))
    clone.reset(seed=0)
    assert np.isfinite(clone.step(np.zeros(4))[1])


@pytest.mark.parametrize("kwargs", [{"joint_limits": "human"}, {"model_path": "assets/panda.xml"}], ids=str)
def test_a_reset_start_without_q0_starts_the_tip_there(kwargs):
    """The model's default reach carries its q0 (the paper's arm with human ranges, another model's keyframe);
    a reset that moves the start without giving q0_rad solves it, and the tip starts on x_ref(0)."""
    import mujoco

    env = gym.make("Arm4DOF-v0", **kwargs).unwrapped
    data = mujoco.MjData(env.model)
    data.qpos[:] = env.model.qpos0 + 0.3
    mujoco.mj_kinematics(env.model, data)
    start = data.site_xpos[env.robot.site_id].copy()
    _, info = env.reset(seed=0, options={"start_m": start, "end_m": start})
    assert info["tracking_error_m"] < 1e-9
    _, info = env.reset(seed=0)  # the default start keeps its default q0
    assert info["tracking_error_m"] < 1e-9
    env.close()


@pytest.mark.parametrize("vectorized", [False, True], ids=["single", "batched"])
def test_a_random_reach_with_a_given_start_starts_the_tip_there(vectorized):
    """task="random": a reset that gives start_m without q0_rad overrides the drawn start, so the arm starts
    at it (solved by IK), not at the drawn angles with the reference elsewhere; a start out of reach raises."""
    start = [1.0, 1.0, 1.0]
    if vectorized:
        env = gym.make_vec("Arm4DOF-v1", 2, task="random")
        _, info = env.reset(seed=0, options={"start_m": start})
        obs, _, _, _, _ = env.step(np.zeros((2, 4)))
        errors = np.linalg.norm(obs[:, 12:15] - obs[:, 15:18], axis=1)
    else:
        env = gym.make("Arm4DOF-v1", task="random")
        _, info = env.reset(seed=0, options={"start_m": start})
        errors = np.array([info["tracking_error_m"]])
    assert np.all(errors < 0.01), errors  # the first step moves the tip only a few mm off x_ref
    with pytest.raises(UsageError, match="out of reach"):
        env.reset(seed=0, options={"start_m": [100.0, 0.0, 0.0]})
    env.close()


@pytest.mark.parametrize("errors", ["warn", "raise"])
@pytest.mark.parametrize("huge", [1e300, 1.7e308])
def test_a_huge_finite_action_is_clipped_without_a_floating_point_warning(errors, huge):
    """1e300 and 1.7e308 are finite, so they are clipped to the box like any out-of-range action: the finiteness
    check's fast path (whose sum overflows to inf for 1.7e308) must neither warn (an error under ``-W error``)
    nor raise under np.seterr, and inf or NaN, also as inf and -inf together, is still refused."""
    import warnings

    env = gym.make("Arm4DOF-v0", **KW)
    env.reset(seed=0)
    with warnings.catch_warnings(), np.errstate(all=errors):
        warnings.simplefilter("error")
        _, reward, _, _, _ = env.step(np.full(4, huge))
        assert np.isfinite(reward)
        for bad in ([0.0, np.inf, 0.0, 0.0], [np.inf, -np.inf, 0.0, 0.0], [0.0, 0.0, np.nan, 0.0]):
            with pytest.raises(ActionError, match="NaN or inf"):
                env.step(np.array(bad))
    env.close()


@pytest.mark.parametrize("bad", ["0.5", True], ids=repr)
def test_a_weight_that_is_a_string_or_a_bool_is_refused_as_a_gain_is(bad) -> None:
    """The env's weights took anything float() takes: "0.5" was kept as a string (a TypeError at the first
    reward) and True read as 1; a controller's gains refuse both, with the same words."""
    from arm4dof.envs.gym.task import RewardWeights

    with pytest.raises(UsageError, match=r"^effort must be a number, got "):
        RewardWeights(effort=bad)
    env = Arm4DOFEnv(**KW)
    for name in ("settle_s", "noise"):
        with pytest.raises(UsageError, match=rf"^{name} must be a number, got "):
            env.reset(options={name: bad})


@pytest.mark.parametrize("make", [lambda: gym.make("Arm4DOF-v1").unwrapped,
                                  lambda: gym.make("Arm4DOF-v0", **KW).unwrapped,
                                  lambda: BatchedArm4DOFEnv(2, **KW)], ids=["v1", "v0", "batched"])
def test_a_reset_after_the_models_timestep_changed_names_the_env_not_a_policy(make) -> None:
    """The env's robot, control period and episode plans are for the h it was made with: a reset after
    ``model.opt.timestep`` changed ran the batched env (and, before the one same-arm check, the single
    ones) on with them, and the single ones then refused it as "the policy was built for a model ..."."""
    env = make()
    env.reset(seed=0)
    h = env.model.opt.timestep
    env.model.opt.timestep = 2 * h
    with pytest.raises(UsageError, match=rf"^the model's timestep is {2 * h} s, but this env was made for {h} s "
                                         r"\(.*\): set it back, or make a new env"):
        env.reset(seed=0)
    env.model.opt.timestep = h
    env.reset(seed=0)  # set back, it runs as before
