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
