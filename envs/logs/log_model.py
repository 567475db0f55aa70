"""The model a run log was recorded on, rebuilt from its provenance record to replay the log.

A log of ``arm4dof run`` names its model in the ``arm4dof`` metadata record: ``model_file`` (the MJCF
file as given, or ``assets/...`` for a shipped one), ``attach_motors``, ``joint_limits`` and
``model_sha256`` (of the compiled model, :func:`~arm4dof.envs.logs.provenance.model_sha256`); a campaign run's
log also names its ``motor_scale``, and a log of a Gymnasium env (``RecordMcap``) names its env's model so too.
:func:`log_model` builds a foreign model again and replays on it only if its hash is the recorded one; a log of
the shipped arm (or of no named model) replays on the shipped arm as it is, whatever its joint ranges, motors or
timestep (the replay reads only the joint angles and the tip).
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco

from arm4dof.errors import ModelFileError, UsageError

__all__ = ["log_model", "model_candidates"]

#: The package root: ``model_file`` entries like ``assets/arm4dof.xml`` are relative to it.
_PACKAGE_ROOT = Path(__file__).resolve().parents[2]


def model_candidates(model_file: str, log: Path) -> list[Path]:
    """Where the recorded ``model_file`` may be: as it is (absolute, or relative to the current
    directory), then relative to the package (a shipped model) and to the log's directory."""
    path = Path(model_file)
    if path.is_absolute():
        return [path]
    return list(dict.fromkeys([path, _PACKAGE_ROOT / path, log.parent / path]))


def log_model(log: str | Path) -> mujoco.MjModel:
    """The model the run log ``log`` was recorded on: its recorded ``model_file`` (with the recorded
    motors and joint ranges) whose compiled model has the recorded ``model_sha256``; the shipped arm
    for a log that names no model file.

    Raises:
        ModelFileError: If the recorded file is missing or has changed since (its hash differs),
            naming it (exit status 1).
        McapFileError: If ``log`` is not a readable run log.
    """
    from arm4dof.assets import load_model
    from arm4dof.assets.build import build_model, scale_motors
    from arm4dof.assets.motors import load_datasheet
    from arm4dof.envs.logs.mcap_io import metadata_json, metadata_of
    from arm4dof.envs.logs.provenance import model_sha256

    log = Path(log)
    record = metadata_of(log).get("arm4dof", {})
    model_file = record.get("model_file")
    if not model_file or _is_shipped_arm(model_file, log):  # replayed on the arm as shipped, whatever its options
        return load_model()
    motors = metadata_json(record, "attach_motors")
    found = [p for p in model_candidates(model_file, log) if p.is_file()]
    if not found:
        raise ModelFileError(f"{log} was recorded on {model_file}, which is missing: give the model with --model")
    wanted, hashes, scale = record.get("model_sha256"), [], _motor_scale(record, log)
    datasheet = None if motors is None else load_datasheet(Path(motors))
    for path in found:
        model = build_model(path, motors=datasheet, joint_limits=record.get("joint_limits") or "model")
        if record.get("timestep_s"):  # a run's --timestep-ms is part of the compiled model it hashed
            model.opt.timestep = float(record["timestep_s"])
        if scale != 1.0:  # a campaign's motor_scale axis, likewise
            try:
                scale_motors(model, scale)
            except UsageError as exc:
                raise ModelFileError(f"{log} records an unusable motor_scale ({exc}): give the model with "
                                     "--model") from None
        hashes.append(model_sha256(model))
        if wanted is None or hashes[-1] == wanted:
            return model
    scaled = "" if scale == 1.0 else f" with the recorded motor_scale {scale:g}"
    raise ModelFileError(f"{log} was recorded on {model_file} (sha256 {wanted[:12]}...), which has changed since "
                         f"({found[0]} compiles{scaled} to sha256 {hashes[0][:12]}...): give the recorded model with "
                         "--model")


def _motor_scale(record: dict, log: Path) -> float:
    """The recorded ``motor_scale`` (1 when there is none).

    Raises:
        ModelFileError: If it is not a number (:func:`~arm4dof.assets.build.scale_motors` checks its range).
    """
    from arm4dof.envs.logs.mcap_io import metadata_json

    scale = metadata_json(record, "motor_scale")
    if scale is None:
        return 1.0
    if isinstance(scale, bool) or not isinstance(scale, (int, float)):
        raise ModelFileError(f"{log} records motor_scale {scale!r}, which is not a number: give the model with --model")
    return float(scale)


def _is_shipped_arm(model_file: str, log: Path) -> bool:
    """Whether a recorded ``model_file`` (looked for as :func:`model_candidates` says) is the arm this package
    ships (``assets/arm4dof.xml``)."""
    from arm4dof.assets import model_path

    shipped = model_path().resolve()
    return any(p.resolve() == shipped for p in model_candidates(model_file, log) if p.is_file())
