"""The ``arm4dof`` metadata record of a run: controller, weights, motors, seed, versions, model hash."""

from __future__ import annotations

import hashlib
import json
import tomllib
from importlib import metadata as importlib_metadata
from pathlib import Path

import mujoco
import numpy as np

from arm4dof.controllers.robot import Robot

__all__ = ["run_metadata", "model_sha256", "package_version"]


def model_sha256(model: mujoco.MjModel) -> str:
    """SHA-256 of the compiled model (its MJB bytes, as ``mj_saveModel`` writes them)."""
    buf = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return hashlib.sha256(buf.tobytes()).hexdigest()


def package_version() -> str:
    """The installed ``arm4dof`` version, or the source tree's ``pyproject.toml`` version + ``+source``."""
    try:
        return importlib_metadata.version("arm4dof")
    except importlib_metadata.PackageNotFoundError:
        pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
        try:
            return tomllib.loads(pyproject.read_text())["project"]["version"] + "+source"
        except (OSError, KeyError, tomllib.TOMLDecodeError):
            return "unknown"


def motor_data(model: mujoco.MjModel) -> list[dict[str, object]]:
    """Per motor: name, R [Ohm], K [N m/A], L/R [s], gear, voltage range [V], torque limit [N m]."""
    r = Robot(model)
    return [{"name": model.actuator(i).name or f"motor{i}", "joint": model.joint(int(model.dof_jntid[d])).name,
             "resistance_ohm": float(r.resistance_ohm[i]), "motor_constant_nm_per_a": float(r.motorconst[i]),
             "electrical_time_constant_s": float(r.tau_e_s[i]), "gear": float(r.gear[i]),
             "voltage_range_v": r.ctrlrange_v[i].tolist(),
             "joint_torque_limit_nm": float(r.force_limit_nm[i]) if np.isfinite(r.force_limit_nm[i]) else None}
            for i, d in enumerate(r.act_dof)]


def run_metadata(model: mujoco.MjModel, *, controller: str, weights: str = "n/a", seed: int | None = None,
                 **extra: object) -> dict[str, str]:
    """The metadata record (string values; lists and dicts as JSON).

    Args:
        model: The simulated model (hashed, and its motors listed).
        controller: Controller name, or what drove the arm (e.g. a policy).
        weights: The weight the criterion used.
        seed: The random seed; ``None`` for a run with no random input (recorded as ``none``).
        **extra: Further entries, e.g. ``duration_s``.
    """
    out = {"controller": controller, "weights": weights, "seed": "none" if seed is None else str(int(seed)),
           "package_version": package_version(), "mujoco_version": mujoco.__version__,
           "model_sha256": model_sha256(model), "timestep_s": repr(float(model.opt.timestep)),
           "motors": json.dumps(motor_data(model))}
    out.update({k: v if isinstance(v, str) else json.dumps(v) for k, v in extra.items()})
    return out
