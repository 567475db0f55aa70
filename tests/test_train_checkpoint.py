"""What ``arm4dof train`` checkpoints and what ``--resume`` accepts: a complete checkpoint of the same settings."""

from __future__ import annotations

import json

import pytest

from arm4dof.errors import InputFileError, UsageError
from arm4dof.experiments.train_checkpoint import (CHECKPOINT, CHECKPOINTS, check_fresh, read_checkpoint,
                                                  write_checkpoint)

SETTINGS = {"mode": "direct", "algo": "ppo", "n_envs": 4, "seed": 0}


class _Saves:
    """Stands for the SB3 model and VecNormalize: ``save(path)`` writes its text."""

    def __init__(self, text: str, steps: int = 0) -> None:
        self.text, self.num_timesteps = text, steps

    def save(self, path) -> None:
        with open(path, "w") as fh:
            fh.write(self.text)


def _trained(out, steps, curve):
    out.mkdir(exist_ok=True)
    write_checkpoint(out, SETTINGS, _Saves(f"policy {steps}", steps), _Saves(f"norm {steps}"), curve)


def test_a_checkpoint_names_its_own_files_and_replaces_the_one_before(tmp_path):
    out = tmp_path / "run"
    _trained(out, 1024, [{"steps": 1024, "wall_s": 0.5}])
    _trained(out, 2048, [{"steps": 1024, "wall_s": 0.5}, {"steps": 2048, "wall_s": 1.0}])
    got = read_checkpoint(out, SETTINGS)
    assert got.steps == 2048 and [p["steps"] for p in got.curve] == [1024, 2048]
    assert (got.files / "policy.zip").read_text() == "policy 2048"
    assert [d for d in (out / CHECKPOINTS).iterdir()] == [got.files]  # the earlier one's directory is gone


def test_a_kill_while_the_next_checkpoint_is_written_keeps_the_last_complete_one(tmp_path):
    out = tmp_path / "run"
    _trained(out, 1024, [{"steps": 1024, "wall_s": 0.5}])
    partial = out / CHECKPOINTS / "2048-dead"  # the next one's files, killed before checkpoint.json named them
    partial.mkdir()
    (partial / "vecnormalize.pkl").write_text("norm 2048")
    got = read_checkpoint(out, SETTINGS)
    assert got.steps == 1024 and (got.files / "policy.zip").read_text() == "policy 1024"


@pytest.mark.parametrize("damage, error, says", [
    (lambda out, f: (f / "policy.zip").write_text("edited"), InputFileError, "is damaged"),
    (lambda out, f: (f / "vecnormalize.pkl").unlink(), InputFileError, "is damaged"),
    (lambda out, f: (out / CHECKPOINT).write_text("{"), InputFileError, "is not a readable training checkpoint"),
    (lambda out, f: (out / CHECKPOINT).write_text('{"steps": 1}'), InputFileError, "is not a readable training"),
    (lambda out, f: (out / CHECKPOINT).unlink(), UsageError, "has no training checkpoint"),
    (lambda out, f: (out / "summary.json").write_text("{}"), UsageError, "holds a finished training"),
])
def test_a_checkpoint_that_cannot_be_resumed_is_refused_in_words(tmp_path, damage, error, says):
    """A damaged or unreadable checkpoint is a file error (exit 1); none, or a finished training, a usage one (2)."""
    out = tmp_path / "run"
    _trained(out, 1024, [])
    damage(out, next((out / CHECKPOINTS).iterdir()))
    with pytest.raises(error, match=says) as caught:
        read_checkpoint(out, SETTINGS)
    assert caught.value.exit_status == (1 if error is InputFileError else 2)


def test_other_settings_are_named_with_both_values(tmp_path):
    _trained(tmp_path / "run", 1024, [])
    with pytest.raises(UsageError, match=r"algo: 'ppo' there, 'sac' now; n_envs: 4 there, 8 now"):
        read_checkpoint(tmp_path / "run", {**SETTINGS, "algo": "sac", "n_envs": 8})


def test_a_new_training_over_an_unfinished_one_is_refused(tmp_path):
    out = tmp_path / "run"
    _trained(out, 1024, [])
    with pytest.raises(UsageError, match="holds an unfinished training.*--resume"):
        check_fresh(out)
    (out / "summary.json").write_text(json.dumps({"algo": "ppo"}))
    check_fresh(out)  # a finished one is replaced


def test_a_new_training_leaves_another_commands_summary_alone(tmp_path):
    """--out of an arm4dof paper run (its summary.json is not a training's) is refused, and nothing is removed."""
    from arm4dof.experiments.train import train

    (tmp_path / "summary.json").write_text(json.dumps({"controllers": {}}))
    with pytest.raises(UsageError, match="holds a summary.json that is not a training's"):
        train(steps=512, n_envs=4, out=tmp_path)
    assert json.loads((tmp_path / "summary.json").read_text()) == {"controllers": {}}
