"""A training's checkpoints in its ``--out``, and what ``arm4dof train --resume`` takes from them.

At every curve point (:mod:`.train`) the training writes, each file atomically and in this order:

* ``curve.csv``: the curve's points so far;
* ``vecnormalize.pkl`` and ``policy.zip``: the observation and reward normalisation and the policy;
* ``checkpoint.json``: the settings that shape the training (mode, algo, envs, seed, base controller, curve
  interval, env arguments, hyperparameters), the steps trained, the curve's points and the SHA-256 of the
  other three files: written last, so it names a complete checkpoint.

A killed training keeps the last checkpoint. ``--resume`` continues it to ``--steps`` with the same settings;
it refuses other settings (naming them), a directory without a checkpoint, a finished training
(``summary.json``) and a checkpoint whose files are not those it names (killed while it was written).
"""

from __future__ import annotations

import csv
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from arm4dof.envs.logs.outputs import AtomicOutput, write_atomic
from arm4dof.errors import UsageError

__all__ = ["CHECKPOINT", "Resumed", "read_checkpoint", "save_policy", "write_checkpoint", "write_curve"]

#: The file that names a complete checkpoint.
CHECKPOINT = "checkpoint.json"
_FILES = ("curve.csv", "vecnormalize.pkl", "policy.zip")


def write_curve(out: Path, curve: list[dict[str, float]], columns: tuple[str, ...]) -> None:
    """``curve.csv``: the points so far, replaced atomically."""
    with AtomicOutput(out / "curve.csv", "learning curve") as tmp, tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(curve)


def save_policy(out: Path, model, vec) -> None:
    """``vecnormalize.pkl`` then ``policy.zip``, each replaced atomically."""
    with AtomicOutput(out / "vecnormalize.pkl", "normalisation") as tmp:
        vec.save(str(tmp))
    with AtomicOutput(out / "policy.zip", "policy") as tmp:
        model.save(tmp)


def write_checkpoint(out: Path, settings: dict[str, Any], model, vec, curve: list[dict[str, float]],
                     columns: tuple[str, ...]) -> None:
    """One checkpoint (module docstring): the curve, the normalisation, the policy, then ``checkpoint.json``."""
    write_curve(out, curve, columns)
    save_policy(out, model, vec)
    record = {"settings": settings, "steps": int(model.num_timesteps), "curve_points": len(curve),
              "sha256": {name: _sha256(out / name) for name in _FILES}}
    write_atomic(out / CHECKPOINT, json.dumps(record, indent=2) + "\n", "checkpoint")


@dataclass(frozen=True)
class Resumed:
    """What a resumed training starts from: the steps trained and the curve's points so far (``steps`` an int,
    the rest floats, as the training made them)."""

    steps: int
    curve: list[dict[str, float]]


def read_checkpoint(out: Path, settings: dict[str, Any]) -> Resumed:
    """The checkpoint in ``out`` that a training of ``settings`` resumes.

    Raises:
        UsageError: If ``out`` has no checkpoint, holds a finished training, has a checkpoint of other settings
            (naming them, with both values) or one whose files are not those it names.
    """
    if (out / "summary.json").exists():
        raise UsageError(f"{out} holds a finished training (summary.json): nothing to resume; give another --out")
    try:
        record = json.loads((out / CHECKPOINT).read_text())
        steps, points, hashes, saved = (int(record["steps"]), int(record["curve_points"]), dict(record["sha256"]),
                                        record["settings"])
    except FileNotFoundError:
        raise UsageError(f"{out} has no training checkpoint ({CHECKPOINT}) to resume: drop --resume") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"{out / CHECKPOINT} is not a training checkpoint ({exc}): start again without --resume") from None
    differ = sorted(k for k in set(saved) | set(settings) if saved.get(k) != settings.get(k))
    if differ:
        said = "; ".join(f"{k}: {saved.get(k)!r} there, {settings.get(k)!r} now" for k in differ)
        raise UsageError(f"{out} holds a training with other settings ({said}): resume it with its own, or give "
                         "another --out")
    torn = [name for name in _FILES if not (out / name).is_file() or _sha256(out / name) != hashes.get(name)]
    if torn:
        raise UsageError(f"the checkpoint in {out} is incomplete ({', '.join(torn)} not the file it names: the "
                         "training was killed while writing it); start again without --resume")
    with open(out / "curve.csv", newline="") as fh:
        curve = [{k: int(v) if k == "steps" else float(v) for k, v in row.items()} for row in csv.DictReader(fh)]
    return Resumed(steps=steps, curve=curve[:points])


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()
