"""A short SB3 training smoke test on the batched env (skipped without the ``[rl]`` extra) and the VecEnv adapter."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import arm4dof  # noqa: E402,F401 - registers the ids
from arm4dof.envs.gym.registration import V1_MAX_EPISODE_STEPS  # noqa: E402
from arm4dof.envs.gym.sb3_vec import BatchVecEnv  # noqa: E402
from arm4dof.experiments.cli import main  # noqa: E402


def test_vec_env_resets_ended_envs_in_the_same_step() -> None:
    vec = BatchVecEnv(gym.make_vec("arm4dof:Arm4DOF-v1", 2, task="random"))
    vec.seed(4)
    first = vec.reset()
    single = gym.make("arm4dof:Arm4DOF-v1", task="random")
    np.testing.assert_array_equal(first[1], single.reset(seed=5)[0])  # sub-env i is seeded seed + i
    for k in range(V1_MAX_EPISODE_STEPS):
        obs, reward, done, infos = vec.step(np.zeros((2, 4), dtype=np.float32))
        assert reward.shape == (2,) and done.all() == (k == V1_MAX_EPISODE_STEPS - 1)
    assert all(i["TimeLimit.truncated"] and i["terminal_observation"].shape == (31,) for i in infos)
    assert not np.array_equal(obs, np.stack([i["terminal_observation"] for i in infos]))  # new episodes
    assert infos[0]["goal_error_m"] > 0



def test_vec_env_applies_each_sub_envs_own_reset_options() -> None:
    """SB3's ``set_options`` takes one dict per env: each sub-environment starts its episode with its own."""
    vec = BatchVecEnv(gym.make_vec("arm4dof:Arm4DOF-v1", 3))
    ends = [(1.2, 0.6, 1.1), (1.1, 1.0, 0.9), (1.0, 0.8, 1.2)]
    vec.seed(0)
    vec.set_options([{"end_m": end} for end in ends])
    obs = vec.reset()
    goal = obs[:, 27:30] + obs[:, 12:15]  # xk - x, plus x
    np.testing.assert_allclose(goal, ends, atol=1e-12)
    vec.set_options({"end_m": ends[1]})  # one dict: every env
    np.testing.assert_allclose(vec.reset()[:, 27:30] + obs[:, 12:15], [ends[1]] * 3, atol=1e-12)
    vec.close()


def test_arm4dof_train_smoke(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    status = main(["train", "--steps", "512", "--n-envs", "4", "--eval-every", "256", "--eval-episodes", "4",
                   "--out", str(out)])
    assert status == 0
    summary = json.loads((out / "summary.json").read_text())
    # PPO trains whole rollouts of 256 x 4 steps: 1024 trained for 512 asked, and every output says 1024
    assert summary["steps"] == 1024 and summary["steps_requested"] == 512
    # the options that shaped the curve and the final rows are named: every point at 256 steps, 4 reaches each
    assert summary["eval_every"] == 256 and summary["eval_episodes"] == 4 and summary["curve_episodes"] == 32
    assert summary["threads"] == 1
    # the env's effective settings, not only the flags given: those of the env the training makes
    env = gym.make("arm4dof:Arm4DOF-v1", task="random")
    w = env.unwrapped.weights
    assert summary["env"]["reward_weights"] == {"tracking_per_m": w.tracking_per_m, "energy_per_j": w.energy_per_j,
                                                "effort": w.effort}
    assert summary["env"]["mode"] == "direct" and summary["env"]["frame_skip"] == env.unwrapped.frame_skip
    assert summary["env"]["control_period_s"] == pytest.approx(env.unwrapped.dt)
    env.close()
    assert "episode" not in summary["env"]  # each reach is drawn anew: one of them would stand for none
    assert summary["target_rule"] == "final goal error <= 0.05 m"
    assert summary["reaches"] == {"curve": {"episodes": 32, "seed": 1_010_000}, "final": {"episodes": 4,
                                                                                         "seed": 1_000_000}}
    assert "\nppo direct: 1024 steps (--steps 512, rounded up to whole rollouts) in" in capsys.readouterr().out
    assert {"zero action", "random action", "velocity controller"} <= set(summary["baselines"])
    assert summary["baselines"]["velocity controller"]["final_goal_error_m"] < 1e-3
    for name in ("curve.csv", "curve.png", "policy.zip", "vecnormalize.pkl", "summary.json"):
        assert (out / name).stat().st_size > 0
    rows = (out / "curve.csv").read_text().splitlines()
    assert rows[0].startswith("steps,wall_s,final_goal_error_m")
    steps = [int(r.split(",")[0]) for r in rows[1:]]  # every 256 steps, to the end of PPO's last rollout
    assert steps == list(range(256, 1025, 256))


def test_a_killed_training_keeps_its_curve_and_checkpoint_and_resumes(tmp_path, capsys) -> None:
    """SIGTERM mid-run: exit 143, curve.csv holds the points taken so far, the checkpoint loads, no summary.json
    (the run did not finish; an earlier run's is gone), no partials. --resume with other settings is refused
    naming them; with the same ones it continues from the checkpoint to --steps, the killed run's curve first."""
    import os
    import pickle
    import signal
    import subprocess
    import sys
    import time

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"algo": "ppo", "mode": "direct"}))  # an earlier, finished run's
    flags = ["--n-envs", "4", "--eval-every", "1024", "--eval-episodes", "4", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "arm4dof.experiments", "train", "--steps", "10000000", *flags],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and not (out / "checkpoint.json").exists():
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.1)
        assert (out / "checkpoint.json").exists(), "no checkpoint within 240 s"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 143
    finally:
        proc.kill()
    killed = _rows(out / "curve.csv")
    assert killed and all(float(r["steps"]) >= 1024 for r in killed)
    assert not (out / "summary.json").exists() and not list(out.rglob(".*partial*"))
    at_kill = json.loads((out / "checkpoint.json").read_text())
    PPO.load(out / at_kill["files"] / "policy.zip", device="cpu")
    with open(out / at_kill["files"] / "vecnormalize.pkl", "rb") as fh:
        assert isinstance(pickle.load(fh), VecNormalize)
    assert main(["train", "--steps", "4096", "--seed", "3", *flags, "--resume"]) == 2
    err = capsys.readouterr().err
    assert "other settings (seed: 0 there, 3 now)" in err and len(err.strip().splitlines()) == 1, err
    assert main(["train", "--steps", "4096", *flags]) == 2  # a new training would replace the unfinished one
    assert "holds an unfinished training (checkpoint.json): continue it with --resume" in capsys.readouterr().err
    done, points = int(at_kill["steps"]), len(at_kill["curve"])
    assert main(["train", "--steps", str(done + 1024), *flags, "--resume"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed_from_steps"] == done and summary["steps"] >= done + 1024
    curve = _rows(out / "curve.csv")
    assert curve[:points] == killed[:points] and len(curve) > points  # the checkpoint's points, then new ones
    steps = [int(r["steps"]) for r in curve]
    assert steps == sorted(set(steps)) and steps[-1] >= done + 1024
    assert main(["train", "--steps", "8192", *flags, "--resume"]) == 2
    assert "holds a finished training" in capsys.readouterr().err


def test_resume_without_a_checkpoint_is_refused(tmp_path, capsys) -> None:
    assert main(["train", "--steps", "512", "--n-envs", "4", "--out", str(tmp_path / "none"), "--resume"]) == 2
    assert "has no training checkpoint (checkpoint.json) to resume: drop --resume" in capsys.readouterr().err


def _rows(path):
    import csv

    try:
        with open(path, newline="") as fh:
            return list(csv.DictReader(fh))
    except FileNotFoundError:
        return []


def test_a_training_refuses_an_out_another_process_holds(tmp_path, capsys) -> None:
    """Two trainings on one --out would interleave their checkpoints: the second is refused, naming the holder."""
    from arm4dof.experiments.campaign.outdir import OutputLock

    out = tmp_path / "run"
    with OutputLock(out):
        assert main(["train", "--steps", "512", "--n-envs", "4", "--out", str(out)]) == 2  # as a campaign's
    err = capsys.readouterr().err
    assert "is in use by another arm4dof process" in err and len(err.strip().splitlines()) == 1, err
    assert not (out / "curve.csv").exists()


def test_the_curve_title_names_what_shaped_the_curve() -> None:
    from arm4dof.experiments.train import target_rule
    from arm4dof.experiments.train_outputs import curve_title

    env = {"base_controller": "energy", "residual_scale_nm": 4.0, "control_period_s": 0.01,
           "reward_weights": {"tracking_per_m": 1000.0, "energy_per_j": 7.0, "effort": 0.0}}
    summary = {"mode": "residual", "algo": "sac", "seed": 3, "n_envs": 8, "env": env}
    assert curve_title(summary) == ("sac residual on energy, residual scale 4 N m; seed 3, 8 envs; reward weights "
                                    "1000 /m, 7 /J, effort 0; control period 10 ms")
    assert target_rule("residual").startswith("mean tracking error < 0.001 m and less electrical energy")
