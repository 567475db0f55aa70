"""Bad inputs of Arm4DOF-v1, its batched env and ``arm4dof train``: typed errors before anything is allocated."""

from __future__ import annotations

import gymnasium as gym
import pytest

import arm4dof  # noqa: F401 - registers the ids
from arm4dof.errors import UsageError
from arm4dof.experiments.cli import main

ID = "arm4dof:Arm4DOF-v1"


@pytest.mark.filterwarnings("ignore:.*out of date:DeprecationWarning")
def test_make_vec_refuses_a_batch_beyond_memory_before_allocating() -> None:
    for env_id in (ID, "arm4dof:Arm4DOF-v0"):
        with pytest.raises(UsageError, match=r"num_envs = 1000000000 envs at 250 kB each need about 2\.33e\+05 GiB"):
            gym.make_vec(env_id, 10**9)


def test_make_vec_memory_check_uses_the_available_memory(monkeypatch) -> None:
    from arm4dof.envs.core import memory
    from arm4dof.envs.gym.batched import BYTES_PER_ENV

    monkeypatch.setattr(memory, "available_memory_bytes", lambda: 10 * BYTES_PER_ENV)
    assert gym.make_vec(ID, 10).num_envs == 10
    with pytest.raises(UsageError, match="choose a smaller num_envs"):
        gym.make_vec(ID, 11)


def test_train_refuses_n_envs_beyond_memory_before_writing(tmp_path, capsys) -> None:
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "run"
    assert main(["train", "--n-envs", "1000000000", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "n_envs = 1000000000 envs at" in err and "GiB" in err and "choose a smaller n_envs" in err
    assert not out.exists()


def test_residual_scale_nm_is_checked_in_both_modes_and_named() -> None:
    for value in (-1.0, float("nan"), 3.0):  # the direct mode has no residual: a value would be ignored
        with pytest.raises(UsageError, match="residual_scale_nm is an option of the residual mode"):
            gym.make(ID, residual_scale_nm=value)
    for value in (1e300, 47.08, 0.0, -1.0, float("nan"), float("inf"), "abc", True, [10.0]):
        with pytest.raises(UsageError, match=r"residual_scale_nm must be a number of N m in \(0, 47\.07\]"):
            gym.make(ID, base_controller="velocity", residual_scale_nm=value)
    assert gym.make(ID, base_controller="velocity", residual_scale_nm=47.07).unwrapped.residual_scale_nm == 47.07
    assert gym.make(ID, base_controller="velocity").unwrapped.residual_scale_nm == 10.0


@pytest.mark.filterwarnings("ignore:.*out of date:DeprecationWarning")
def test_a_huge_frame_skip_is_blamed_on_frame_skip() -> None:
    """frame_skip = 1e9 makes one control step of 1e6 s; the 2 s episode is not 1e9 physics steps long."""
    message = r"frame_skip = 1000000000 makes one control step 1e\+06 s \(1000000000 physics steps of 0\.001 s\)"
    for make in (lambda: gym.make(ID, frame_skip=10**9), lambda: gym.make_vec(ID, 2, frame_skip=10**9),
                 lambda: gym.make("arm4dof:Arm4DOF-v0", frame_skip=10**9)):
        with pytest.raises(UsageError, match=message):
            make().reset(seed=0)
    env = gym.make(ID)
    with pytest.raises(UsageError, match=r"duration_s \+ settle_s = 1e\+06 s is 100000000 control steps of 0\.01 s"):
        env.reset(seed=0, options={"duration_s": 1e6 - 1})


def test_train_refuses_a_base_controller_in_the_direct_mode(tmp_path, capsys) -> None:
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "run"
    assert main(["train", "--mode", "direct", "--base-controller", "energy", "--steps", "1", "--n-envs", "1",
                 "--eval-episodes", "1", "--out", str(out)]) == 2
    assert "--base-controller energy) is an option of the residual mode" in capsys.readouterr().err
    assert not out.exists()


def test_train_out_must_be_a_directory(tmp_path, capsys) -> None:
    pytest.importorskip("stable_baselines3")
    afile = tmp_path / "afile"
    afile.write_text("mine\n")
    assert main(["train", "--steps", "1", "--n-envs", "1", "--eval-episodes", "1", "--out", str(afile)]) == 2
    assert f"out (--out) must be a directory, and {afile} is a file" in capsys.readouterr().err
    assert afile.read_text() == "mine\n"


def test_train_refuses_a_bad_seed_threads_or_eval_batch_before_writing(tmp_path, capsys) -> None:
    """--seed outside NumPy's 0 .. 2**32 - 1 crashed SB3 after --out was made; --threads 1e8 crashed torch;
    --eval-episodes beyond memory failed only after the training: each a usage error up front, nothing written."""
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "run"
    small = ["--steps", "16", "--n-envs", "2", "--eval-episodes", "1", "--out", str(out)]
    for flags, said in ((["--seed", "-1"], "argument --seed: must be in 0 .. 2**32 - 1 = 4294967295, got -1"),
                        (["--seed", str(2**32)], "must be in 0 .. 2**32 - 1 = 4294967295, got 4294967296"),
                        (["--threads", "100000000"], "nthread (--threads) must be an integer in 1 .. 64"),
                        (["--eval-episodes", "1000000000"], "choose a smaller eval_episodes (--eval-episodes)")):
        assert main(["train", *small, *flags]) == 2, flags
        err = capsys.readouterr().err
        assert said in err and "Traceback" not in err, (flags, err)
        assert not out.exists(), flags
    from arm4dof.experiments.train import train

    with pytest.raises(UsageError, match=r"seed \(--seed\) must be an integer in 0 \.\. 2\*\*32 - 1"):
        train(steps=16, n_envs=2, eval_episodes=1, seed=-1, out=out)
    assert not out.exists()


def test_train_refuses_reward_weights_beyond_float32_and_an_empty_out_before_writing(tmp_path, capsys,
                                                                                      monkeypatch) -> None:
    """--effort-weight 1e39 overflowed SB3's float32 rewards, and the policy's NaN came out as a traceback after
    --out was made; --out '' trained into the current directory. Both are usage errors up front."""
    pytest.importorskip("stable_baselines3")
    monkeypatch.chdir(tmp_path)
    small = ["train", "--steps", "16", "--n-envs", "2", "--eval-episodes", "1"]
    for flags, said in ((["--out", "run", "--effort-weight", "1e39"], "effort_weight (--effort-weight) must be at"),
                        (["--out", "run", "--energy-weight", "1e300"], "energy_weight (--energy-weight) must be at"),
                        (["--out", ""], "argument --out: must be a path")):
        assert main([*small, *flags]) == 2, flags
        err = capsys.readouterr().err
        assert said in err and "Traceback" not in err, (flags, err)
        assert list(tmp_path.iterdir()) == [], flags
    from arm4dof.experiments.train import train

    with pytest.raises(UsageError, match=r"energy_weight \(--energy-weight\) must be at most"):
        train(steps=16, n_envs=2, eval_episodes=1, out=tmp_path / "run", env_kwargs={"energy_weight": 1e39})


def test_train_refuses_env_settings_the_env_refuses_before_touching_out(tmp_path, capsys) -> None:
    """--residual-scale-nm 48 is above the motors' 47.07 N m: the env refuses it, and the training did so only
    once it made its envs, after --out was made and a finished training's outputs there removed."""
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "done"
    out.mkdir()
    (out / "summary.json").write_text('{"algo": "ppo"}\n')  # a finished training's
    (out / "policy.zip").write_bytes(b"policy")
    argv = ["train", "--mode", "residual", "--steps", "16", "--n-envs", "2", "--eval-episodes", "1"]
    assert main([*argv, "--residual-scale-nm", "48", "--out", str(out)]) == 2
    assert "residual_scale_nm must be a number of N m" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["policy.zip", "summary.json"]
    assert main([*argv, "--residual-scale-nm", "48", "--out", str(tmp_path / "new")]) == 2
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("frame_skip", [True, 0, 2.5, "2"])
def test_a_frame_skip_that_is_no_integer_of_at_least_1_is_refused(frame_skip) -> None:
    """True is an int to Python, but as a frame_skip it is no count of physics steps."""
    for env_id in (ID, "arm4dof:Arm4DOF-v0"):
        with pytest.raises(UsageError, match=r"frame_skip must be an integer >= 1, got "):
            gym.make(env_id, frame_skip=frame_skip)
