"""A training's checkpoints in its ``--out``, and what ``arm4dof train --resume`` takes from them.

At every curve point, and once more when the learning ends (before the final evaluation), the training writes a
checkpoint (:func:`write_checkpoint`):

1. ``checkpoints/<steps>-<random>/vecnormalize.pkl`` and ``policy.zip``: the normalisation and the policy, in a new
   directory of their own (each file written atomically);
2. ``checkpoint.json``, replaced atomically: the settings that shape the training (mode, algo, envs, seed, base
   controller, curve interval, env arguments, hyperparameters), the steps trained, the curve's points, the
   checkpoint's directory and the SHA-256 of its two files;
3. the directories of earlier checkpoints are removed.

``checkpoint.json`` names a complete checkpoint at every instant: a training killed at any point keeps its
last one, and the one before stays valid while the next is written. ``--resume`` continues it to ``--steps``
with the same settings (:func:`read_checkpoint`). A new training (no ``--resume``) in a directory that holds
an unfinished one is refused: it would replace it.
"""

from __future__ import annotations

import hashlib
import json
import secrets
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from arm4dof.envs.logs.outputs import AtomicOutput, write_atomic
from arm4dof.errors import InputFileError, UsageError

__all__ = ["CHECKPOINT", "CHECKPOINTS", "Resumed", "check_fresh", "read_checkpoint", "save_policy",
           "write_checkpoint"]

#: The file that names the last complete checkpoint, and the directory of the checkpoints' files.
CHECKPOINT, CHECKPOINTS = "checkpoint.json", "checkpoints"
_FILES = ("vecnormalize.pkl", "policy.zip")


def save_policy(where: Path, model, vec) -> None:
    """``vecnormalize.pkl`` then ``policy.zip`` in ``where``, each written atomically."""
    with AtomicOutput(where / "vecnormalize.pkl", "normalisation") as tmp:
        vec.save(str(tmp))
    with AtomicOutput(where / "policy.zip", "policy") as tmp:
        model.save(tmp)


def write_checkpoint(out: Path, settings: dict[str, Any], model, vec, curve: list[dict[str, float]]) -> None:
    """One checkpoint of the training in ``out`` (module docstring)."""
    steps = int(model.num_timesteps)
    where = out / CHECKPOINTS / f"{steps}-{secrets.token_hex(4)}"  # a new directory even for the same steps
    where.mkdir(parents=True)
    save_policy(where, model, vec)
    record = {"settings": settings, "steps": steps, "curve": curve, "files": where.relative_to(out).as_posix(),
              "sha256": {name: _sha256(where / name) for name in _FILES}}
    write_atomic(out / CHECKPOINT, json.dumps(record, indent=2) + "\n", "checkpoint")
    for old in (out / CHECKPOINTS).iterdir():
        if old.name != where.name:
            shutil.rmtree(old, ignore_errors=True)


@dataclass(frozen=True)
class Resumed:
    """What a resumed training starts from: the steps trained, the curve's points so far and the directory of
    the checkpoint's ``policy.zip`` and ``vecnormalize.pkl``."""

    steps: int
    curve: list[dict[str, float]]
    files: Path


def check_fresh(out: Path) -> None:
    """Refuse to start a new training over an unfinished one in ``out`` (a :class:`UsageError` that says to
    resume it); a finished one's outputs are replaced."""
    if (out / CHECKPOINT).is_file() and not (out / "summary.json").is_file():
        raise UsageError(f"{out} holds an unfinished training ({CHECKPOINT}): continue it with --resume (and its "
                         "own flags), or give another --out")


def read_checkpoint(out: Path, settings: dict[str, Any]) -> Resumed:
    """The checkpoint in ``out`` that a training of ``settings`` resumes.

    Raises:
        UsageError: If ``out`` has no checkpoint, holds a finished training, or has a checkpoint of other
            settings (naming them, with both values).
        InputFileError: If ``checkpoint.json`` cannot be read as a checkpoint, or its files are missing or not
            the ones it names (edited, or damaged since).
    """
    if (out / "summary.json").exists():
        raise UsageError(f"{out} holds a finished training (summary.json): nothing to resume; give another --out")
    record = _record(out)
    saved = record["settings"]
    differ = sorted(k for k in set(saved) | set(settings) if saved.get(k) != settings.get(k))
    if differ:
        said = "; ".join(f"{k}: {saved.get(k)!r} there, {settings.get(k)!r} now" for k in differ)
        raise UsageError(f"{out} holds a training with other settings ({said}): resume it with its own, or give "
                         "another --out")
    files = out / record["files"]
    bad = [name for name in _FILES if not (files / name).is_file() or _sha256(files / name) != record["sha256"].get(name)]
    if bad:
        raise InputFileError(f"the checkpoint in {out} is damaged: {', '.join(str(files / b) for b in bad)} not the "
                             f"file {CHECKPOINT} names; start again without --resume in another --out")
    return Resumed(steps=int(record["steps"]), curve=record["curve"], files=files)


def _record(out: Path) -> dict[str, Any]:
    """``checkpoint.json`` of ``out``, its keys checked."""
    try:
        record = json.loads((out / CHECKPOINT).read_text())
        int(record["steps"]), list(record["curve"]), dict(record["sha256"]), dict(record["settings"])
        record["files"] = str(record["files"])
    except FileNotFoundError:
        raise UsageError(f"{out} has no training checkpoint ({CHECKPOINT}) to resume: drop --resume") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputFileError(f"{out / CHECKPOINT} is not a readable training checkpoint ({exc}); start again "
                             "without --resume in another --out") from None
    return record


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()
