"""Edges of the simulation core and its environments, as a hostile user meets them.

Each case failed once: a diverged step that scored the best reward, a divergence past the
rollout's own end that went unflagged, a state written between steps that the next step
ignored, a failed reset that left the environment half changed, mismatched parts that
raised untyped errors, absurd run lengths, and a chunk that opened a file per logged run.
"""

from __future__ import annotations

import threading

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import arm4dof  # noqa: F401 - registers Arm4DOF-v0
from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.robot import Robot
from arm4dof.envs.core import BatchStepper, DataStepper, ReachTask, Rollout
from arm4dof.envs.core.task import UnreachableTargetError, solve_ik, start_angles
from arm4dof.envs.core.trajectory import HumanLikeReach
from arm4dof.envs.gym.batched import BatchedArm4DOFEnv
from arm4dof.errors import UsageError
from arm4dof.experiments.campaign.driver import MAX_LOGGED_PER_CHUNK, make_chunks
from arm4dof.experiments.campaign.runspec import RunSpec

X_REF = slice(15, 18)


def test_a_diverged_step_keeps_its_reference_and_is_penalised(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to ./MUJOCO_LOG.TXT
    env = gym.make("arm4dof:Arm4DOF-v0", duration_s=0.05).unwrapped
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros(4))
    env.set_state(env.data.qpos.copy(), np.full(4, 1e12))
    obs, reward, _, truncated, info = env.step(np.zeros(4))
    assert truncated and info["diverged"] and np.isfinite(obs).all()
    assert env.data.time == pytest.approx(21e-3, abs=1e-12)  # reset on its own clock, not at t = 0
    np.testing.assert_allclose(obs[X_REF], HumanLikeReach(duration_s=0.05)(21 * 1e-3)[0], atol=1e-12)
    assert reward < -0.05 and info["tracking_error_m"] > 0.05  # the reset arm is far from x_ref(t)


def test_a_divergence_is_flagged_whenever_it_happens(tmp_path, monkeypatch) -> None:
    """Also past the episode's end, and with a frame skip whose periods overrun round(T / h)."""
    monkeypatch.chdir(tmp_path)
    env = gym.make("arm4dof:Arm4DOF-v0", duration_s=0.013, frame_skip=5).unwrapped
    env.reset(seed=0)
    assert env.rollout.n_steps[0] == 15  # three control periods of five steps
    for _ in range(5):  # two periods past truncation
        env.step(np.zeros(4))
    env.set_state(env.data.qpos.copy(), np.full(4, 1e12))
    assert env.step(np.zeros(4))[4]["diverged"]


def test_set_state_is_what_the_next_step_starts_from() -> None:
    env = gym.make("arm4dof:Arm4DOF-v0", action="torque").unwrapped
    env.reset(seed=0)
    env.set_state(env.data.qpos.copy(), np.array([2.0, -2.0, 1.0, 0.5]))
    tau = np.array([10.0, -5.0, 3.0, 1.0])
    env.step(tau)
    np.testing.assert_allclose(env.data.qfrc_actuator, tau, rtol=0, atol=1e-9)  # eqs 9-11 at the new qd
    with pytest.raises(UsageError, match="qpos"):
        env.set_state(np.zeros(3), np.zeros(4))


def test_a_failed_reset_leaves_the_single_env_as_it_was() -> None:
    env = gym.make("arm4dof:Arm4DOF-v0").unwrapped
    env.reset(seed=0)
    before = env.rollout
    with pytest.raises(UsageError, match="out of reach"):
        env.reset(options={"start_m": [9.0, 0.0, 0.0]})
    assert env.rollout is before
    obs, *_ = env.step(np.zeros(4))
    np.testing.assert_allclose(obs[X_REF], HumanLikeReach()(1e-3)[0], atol=1e-12)


def test_a_failed_reset_leaves_the_batched_env_as_it_was() -> None:
    env = BatchedArm4DOFEnv(2)
    env.reset(seed=0)
    with pytest.raises(UsageError, match="out of reach"):
        env.reset(options={"start_m": [9.0, 0.0, 0.0], "reset_mask": np.array([True, False])})
    obs, *_ = env.step(np.zeros((2, 4)))
    np.testing.assert_allclose(obs[:, X_REF], np.tile(HumanLikeReach()(1e-3)[0], (2, 1)), atol=1e-12)


@pytest.mark.parametrize("bad", [{"duration_s": None}, {"duration_s": [1.0, 2.0]}, {"noise": None},
                                 {"end_m": "abc"}])
def test_reset_options_of_the_wrong_type_are_usage_errors(bad) -> None:
    env = gym.make("arm4dof:Arm4DOF-v0").unwrapped
    with pytest.raises(UsageError):
        env.reset(options=bad)


def test_mismatched_parts_of_a_rollout_are_refused() -> None:
    model = load_model()
    ctl = controllers.make("velocity", controllers.Robot(model))
    h = model.opt.timestep
    with pytest.raises(UsageError, match="serves 2 simulations"):
        Rollout(BatchStepper(model, 3, nthread=1), ReachTask(timestep_s=h, batch_size=2), ctl)
    with pytest.raises(UsageError, match="timestep"):
        Rollout(DataStepper(model), ReachTask(timestep_s=0.01), ctl)
    with pytest.raises(UsageError, match="seeds"):
        Rollout(DataStepper(model), ReachTask(timestep_s=h), ctl, seeds=[1, 2])


def test_a_policy_for_another_model_or_none_is_refused_by_the_rollout(arm7) -> None:
    model = load_model()
    h = model.opt.timestep
    for policy in (controllers.make("velocity", controllers.Robot(arm7)), None):
        with pytest.raises(UsageError, match=r"^the policy (was built for a model with \(nv, nu\) = \(7, 7\), the "
                                             r"stepper steps one with \(4, 4\)|must be a controller .*NoneType)"):
            Rollout(BatchStepper(model, 2, nthread=1), ReachTask(timestep_s=h, batch_size=2), policy)


@pytest.mark.parametrize("kwargs, message", [
    ({"batch_size": 0}, r"^batch_size must be an integer >= 1, got 0$"),
    ({"batch_size": 2.0}, r"^batch_size must be an integer >= 1, got 2\.0$"),
    ({"timestep_s": 0}, r"^timestep_s must be a finite number > 0 \[s\].*got 0$"),
    ({"timestep_s": float("nan")}, r"^timestep_s must be a finite number > 0"),
    ({"batch_size": 3, "start_m": np.zeros((2, 3))}, r"^start_m must have shape \(3,\) or \(3, 3\), got \(2, 3\)$"),
    ({"batch_size": 3, "duration_s": [1.0, 1.0]}, r"must be a number or have shape \(3,\), got \(2,\)$"),
    ({"batch_size": 2, "q0_rad": np.zeros((3, 4))}, r"^q0_rad must have shape \(n,\) or \(2, n\), got \(3, 4\)$"),
])
def test_a_reach_task_names_the_argument_and_the_shape_wanted(kwargs, message) -> None:
    with pytest.raises(UsageError, match=message):
        ReachTask(**{"timestep_s": 1e-3, **kwargs})


def test_start_angles_of_the_wrong_length_are_refused_before_the_run() -> None:
    model = load_model()
    ctl = controllers.make("velocity", controllers.Robot(model))
    task = ReachTask(timestep_s=model.opt.timestep, q0_rad=[0.0, 0.0])
    with pytest.raises(UsageError, match=r"^q0_rad must have 4 entries per simulation for this model"):
        Rollout(DataStepper(model), task, ctl)


@pytest.mark.parametrize("batch", [0, -1, 1.5, True])
def test_a_batch_stepper_needs_an_integer_batch(batch) -> None:
    with pytest.raises(UsageError, match=r"^batch_size must be an integer >= 1"):
        BatchStepper(load_model(), batch)


def test_a_batch_stepper_beyond_memory_is_refused_with_the_estimate(monkeypatch) -> None:
    from arm4dof.envs.core import memory
    from arm4dof.envs.core.stepper import BYTES_PER_SIMULATION

    monkeypatch.setattr(memory, "available_memory_bytes", lambda: 10 * BYTES_PER_SIMULATION)
    assert BatchStepper(load_model(), 10, nthread=1).batch_size == 10
    with pytest.raises(UsageError, match=r"^batch_size = 11 simulations at 200 kB each need about .* GiB.*"
                                         r"choose a smaller batch_size"):
        BatchStepper(load_model(), 11)


@pytest.mark.parametrize("duration_s", [1e9, 1e-4, 0.0])
def test_run_lengths_outside_one_step_to_1e8_steps_are_refused(duration_s) -> None:
    with pytest.raises(UsageError, match="run length"):
        ReachTask(timestep_s=1e-3, duration_s=duration_s)


def test_a_chunk_holds_at_most_the_logged_run_limit() -> None:
    runs = [RunSpec(run_id=f"r{i}", controller="velocity", seed=i, mcap=i % 2 == 0) for i in range(400)]
    chunks = make_chunks(runs, 512)
    assert sorted(r.run_id for _, part in chunks for r in part) == sorted(r.run_id for r in runs)
    assert max(sum(r.mcap for r in part) for _, part in chunks) <= MAX_LOGGED_PER_CHUNK


def test_remembered_start_angles_are_the_solvers_and_shared_safely() -> None:
    robot = Robot(load_model(None))
    targets = [np.array([1.0, 1.0, 1.0]), np.array([0.6, 1.4, 0.9]), np.array([1.1, 0.8, 1.2])]
    want = [solve_ik(robot, mujoco.MjData(robot.model), t) for t in targets]
    got: dict[int, list] = {}

    def solve(worker: int) -> None:  # two threads, one robot: one scratch MjData behind a lock
        got[worker] = [start_angles(robot, t) for t in targets * 20]

    threads = [threading.Thread(target=solve, args=(w,)) for w in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for worker in got.values():
        for q, expected in zip(worker, want * 20):
            np.testing.assert_array_equal(q, expected)
    assert not start_angles(robot, targets[0]).flags.writeable
    for _ in range(2):  # a failure is not remembered: it raises every time
        with pytest.raises(UnreachableTargetError):
            start_angles(robot, [9.0, 9.0, 9.0])
