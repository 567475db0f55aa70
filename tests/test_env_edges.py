"""Edges of the Gymnasium envs: the order of calls, reset options of the wrong type, episode lengths."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ClosedEnvironmentError, ResetNeeded

import arm4dof  # noqa: F401 - registers Arm4DOF-v0
from arm4dof.envs.gym.arm_env import Arm4DOFEnv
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
