"""Physically possible results: the current the motors apply, saturation, and targets beyond the reach.

MuJoCo's dcmotor integrates its winding current (``act``) without a limit and clips only the
torque, so the truth these tests compare with is MuJoCo's own ``actuator_force`` over K,
read from a loop of ``mj_step`` written here, apart from the package's rollout.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

import arm4dof  # noqa: F401 - registers Arm4DOF-v0
from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.base import Reference
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State
from arm4dof.envs.core import MetricsSink, ReachTask
from arm4dof.envs.core.trajectory import HumanLikeReach
from arm4dof.envs.gym.batched import BatchedArm4DOFEnv
from arm4dof.experiments.campaign.batch_runner import run_chunk
from arm4dof.experiments.campaign.dataset import RunDataset
from arm4dof.experiments.campaign.runspec import RunSpec
from arm4dof.experiments.cli import main
from arm4dof.experiments.reach import run_reach

MODELS = Path(__file__).resolve().parent / "models"
SHORT_S = 0.05  # the paper's reach in 50 ms: far more torque than the motors have
LIMIT_A = 5.0  # the ESCON drive's current limit (assets/arm4dof.xml)


def _mujoco_truth(duration_s: float) -> tuple[np.ndarray, float]:
    """Per step, MuJoCo's applied motor current ``actuator_force / K`` [A], and h sum u i [J], from a plain
    mj_step loop driven by the velocity criterion with the run's start rule (IK of x0, eq 50's qd0)."""
    model = load_model()
    robot = Robot(model)
    ctrl = controllers.make("velocity", robot, weights="model")
    data = mujoco.MjData(model)
    reach, h = HumanLikeReach(duration_s=duration_s), model.opt.timestep
    task = ReachTask(timestep_s=h, duration_s=duration_s)
    data.qpos[:] = task.start_q(robot, np.arange(1))[0]
    mujoco.mj_forward(model, data)
    ref = Reference(*(np.atleast_2d(v) for v in reach(np.array([0.0]))))  # as the rollout asks
    data.qvel[:] = ctrl.start_velocity(State.from_data(robot, data), ref)[0]
    mujoco.mj_forward(model, data)
    currents, energy = [], 0.0
    for k in range(int(round(duration_s / h))):
        ref = Reference(*(np.atleast_2d(v) for v in reach(np.array([data.time]))))
        u = ctrl(State.from_data(robot, data), ref).voltage_v[0]
        data.ctrl[:] = u
        mujoco.mj_step(model, data)
        applied = data.actuator_force / robot.motorconst
        currents.append(applied.copy())
        energy += h * float(u @ applied)
    return np.array(currents), energy


def test_a_reach_the_motors_cannot_follow_reports_the_applied_current_and_saturates() -> None:
    truth, energy = _mujoco_truth(SHORT_S)
    run = run_reach("velocity", duration_s=SHORT_S)
    s = run.summary
    assert np.all(np.abs(truth) <= LIMIT_A * (1 + 1e-12))  # MuJoCo never applies more than the limit
    np.testing.assert_allclose(s["peak_current_a"], np.abs(truth).max(axis=0), rtol=1e-9)
    assert max(s["peak_current_a"]) <= LIMIT_A * (1 + 1e-12)  # it reported 228 A
    assert s["electrical_energy_j"] == pytest.approx(energy, rel=1e-6)
    assert s["saturated_steps"] == round(SHORT_S / 1e-3) and not s["diverged"]
    assert np.abs(run.trace.current_a).max() <= LIMIT_A * (1 + 1e-12)
    paper = run_reach("velocity").summary  # the paper's 1 s reach stays inside the limits
    assert paper["saturated_steps"] == 0 and max(paper["peak_current_a"]) < LIMIT_A


def test_a_state_beyond_the_current_limit_counts_as_saturated_whatever_the_policy_says() -> None:
    sink = MetricsSink([2], 1e-3, n_joints=1, n_motors=1, current_limit_a=[LIMIT_A])
    z, none = np.zeros((1, 3)), np.zeros((1, 1), dtype=bool)
    for k, current in enumerate((0.0, 9.0, 3.0)):  # step 0 ended at 9 A: its torque was clipped
        sink.add(np.array([k]), z, z, np.array([[current]]), np.zeros((1, 1)), np.zeros((1, 1)),
                 np.ones((1, 1)), none)
    (m,) = sink.metrics()
    assert m["saturated_steps"] == 1 and m["peak_current_a"] == [LIMIT_A]
    assert m["electrical_energy_j"] == pytest.approx(1e-3 * (LIMIT_A + 3.0))


def test_logs_carry_the_applied_current_and_inspect_agrees(tmp_path: Path, capsys) -> None:
    log = tmp_path / "short.mcap"
    summary = run_reach("velocity", duration_s=SHORT_S, mcap_path=log, record_options={"image_rate_hz": 0}).summary
    with open(log, "rb") as f:  # the official reader
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        logged = np.array([[m.current_a for m in msg.motors]
                           for _, _, _, msg in reader.iter_decoded_messages(topics=["/motors"])])
    assert len(logged) == round(SHORT_S / 1e-3) + 1
    assert np.abs(logged).max() <= LIMIT_A * (1 + 1e-12)
    np.testing.assert_array_equal(np.abs(logged).max(axis=0), summary["peak_current_a"])
    assert main(["inspect", str(log), "--json"]) == 0
    inspected = json.loads(capsys.readouterr().out)["metrics"]
    for key in ("peak_current_a", "electrical_energy_j", "saturated_steps"):
        assert inspected[key] == summary[key], key


@pytest.mark.parametrize("model_file", [None, MODELS / "arm7.xml", MODELS / "planar3.xml"],
                         ids=["arm4dof", "arm7", "planar3"])
def test_the_reach_bounds_every_configuration(model_file) -> None:
    model = load_model(model_file)
    robot, data = Robot(model), mujoco.MjData(model)
    lo, hi = np.where(model.jnt_limited[:, None], model.jnt_range, [-np.pi, np.pi]).T
    rng, seen = np.random.default_rng(1), []
    for _ in range(2000):
        data.qpos[:] = rng.uniform(lo, hi)
        mujoco.mj_kinematics(model, data)
        seen.append(float(np.linalg.norm(data.site_xpos[robot.site_id] - robot.base_m)))
        assert not robot.out_of_reach(data.site_xpos[robot.site_id])
    near, far = robot.reach_range_m
    assert near <= min(seen) and max(seen) <= far <= robot.reach_m
    assert far - max(seen) < 0.05 * far  # the shell is tight, not just a bound
    if model_file is None:  # three 1 m segments from the shoulder (Table 1); q2's segment stays level and
        # the last two meet at a right angle, so the tip is between sqrt(2) - 1 and sqrt(2) + 1 m away
        assert robot.reach_m == pytest.approx(3.0) and np.allclose(robot.base_m, 0.0)
        assert robot.reach_range_m == pytest.approx((np.sqrt(2) - 1, np.sqrt(2) + 1), abs=1e-6)
        assert robot.out_of_reach([[2.6, 0, 0], [0, 2.9, 0], [0, 0, 0]]).all()  # within 3 m, yet out of reach


FAR_M = (2.5, 1.5, 1.0)  # 3.08 m from the shoulder: beyond the 2.41 m reach


def test_a_target_beyond_the_reach_is_flagged_in_run_rows_and_env_info(tmp_path: Path, capsys) -> None:
    assert main(["run", "--controller", "velocity", "--duration-s", "0.01", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["unreachable"] is False
    runs = [RunSpec(run_id=f"r{i}", controller="velocity", end_m=end, duration_s=SHORT_S)
            for i, end in enumerate([FAR_M, (1.2, 0.6, 1.1)])]
    rows = run_chunk(runs, nthread=1)
    RunDataset(tmp_path / "runs").write_chunk("c", [{**r, "chunk_id": "c", "chunk_wall_time_s": 0.0} for r in rows])
    table = pq.read_table(tmp_path / "runs").to_pylist()
    assert {r["run_id"]: r["unreachable"] for r in table} == {"r0": True, "r1": False}
    assert all(max(r[f"peak_current_a_{j}"] for j in range(1, 5)) <= LIMIT_A * (1 + 1e-12) for r in table)
    env = gym.make("Arm4DOF-v0", duration_s=SHORT_S).unwrapped
    _, info = env.reset(options={"end_m": list(FAR_M)})
    assert info["unreachable"] is True
    assert env.step(np.zeros(4))[4]["unreachable"] is True
    assert env.reset()[1]["unreachable"] is False
    vec = BatchedArm4DOFEnv(2, duration_s=SHORT_S)
    _, info = vec.reset(seed=0, options={"end_m": list(FAR_M), "reset_mask": np.array([True, False])})
    assert info["unreachable"].tolist() == [True, False]
    vec.reset(seed=0, options={"reset_mask": np.array([False, True])})
    assert vec.step(np.zeros((2, 4)))[4]["unreachable"].tolist() == [True, False]
    vec.close()


@pytest.mark.parametrize("scale", [0.7, 0.8, 1.1])
def test_scaled_motors_keep_the_stated_current_limit_exactly(scale: float) -> None:
    """K i_max / K rounds to 5.000000000000001 A (0.7) or 4.999999999999999 A (0.8, 1.1) when R, K
    and the torque limit are scaled; the limit is the model's 5 A, and no saturated run reports more."""
    from arm4dof.experiments.campaign.batch_runner import scaled_model

    model = scaled_model(scale)
    ratio = model.actuator_forcerange[:, 1] / model.actuator_gainprm[:, 1]
    assert np.all(np.abs(ratio - LIMIT_A) <= 4 * np.spacing(LIMIT_A))  # MuJoCo's own figure, a rounding off
    assert Robot(model).current_limit_a.tolist() == [LIMIT_A] * model.nu
    rows = run_chunk([RunSpec(run_id="s", controller="velocity", duration_s=SHORT_S, motor_scale=scale)], nthread=1)
    assert max(rows[0]["peak_current_a"]) == LIMIT_A and rows[0]["saturated_steps"] > 0
