"""What ``arm4dof train --resume`` accepts: a complete checkpoint of the same settings, nothing else."""

from __future__ import annotations

import hashlib
import json

import pytest

from arm4dof.errors import UsageError
from arm4dof.experiments.train_checkpoint import CHECKPOINT, read_checkpoint

SETTINGS = {"mode": "direct", "algo": "ppo", "n_envs": 4, "seed": 0}


def _checkpoint(out, **change):
    out.mkdir(exist_ok=True)
    (out / "curve.csv").write_text("steps,wall_s\r\n1024,0.5\r\n2048,1.0\r\n")
    (out / "vecnormalize.pkl").write_bytes(b"normalisation")
    (out / "policy.zip").write_bytes(b"policy")
    sha = {n: hashlib.sha256((out / n).read_bytes()).hexdigest() for n in ("curve.csv", "vecnormalize.pkl", "policy.zip")}
    record = {"settings": SETTINGS, "steps": 2048, "curve_points": 1, "sha256": sha, **change}
    (out / CHECKPOINT).write_text(json.dumps(record))
    return out


def test_a_complete_checkpoint_gives_its_steps_and_the_points_it_names(tmp_path):
    got = read_checkpoint(_checkpoint(tmp_path / "run"), SETTINGS)
    assert got.steps == 2048 and got.curve == [{"steps": 1024, "wall_s": 0.5}]  # the point written after it: not


@pytest.mark.parametrize("damage, says", [
    (lambda out: (out / "policy.zip").write_bytes(b"a newer policy"), "incomplete (policy.zip not the file it names"),
    (lambda out: (out / "vecnormalize.pkl").unlink(), "incomplete (vecnormalize.pkl"),
    (lambda out: (out / CHECKPOINT).write_text("{"), "is not a training checkpoint"),
    (lambda out: (out / CHECKPOINT).unlink(), "has no training checkpoint"),
    (lambda out: (out / "summary.json").write_text("{}"), "holds a finished training"),
])
def test_a_checkpoint_that_cannot_be_resumed_is_refused_in_words(tmp_path, damage, says):
    out = _checkpoint(tmp_path / "run")
    damage(out)
    with pytest.raises(UsageError, match=says.replace("(", r"\(")):
        read_checkpoint(out, SETTINGS)


def test_other_settings_are_named_with_both_values(tmp_path):
    with pytest.raises(UsageError, match=r"algo: 'ppo' there, 'sac' now; n_envs: 4 there, 8 now"):
        read_checkpoint(_checkpoint(tmp_path / "run"), {**SETTINGS, "algo": "sac", "n_envs": 8})
