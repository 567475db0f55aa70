"""The model a run drives: an MJCF file, optionally with dcmotors attached and joint ranges set (``MjSpec``).

``build_model(path)`` without changes is :func:`~arm4dof.assets.load_model` (the same compiled
model, bit for bit); ``motors`` (a :class:`~arm4dof.assets.motors.Datasheet`) replaces the
actuators (:func:`~arm4dof.assets.motors.attach_motors`); ``joint_limits="human"`` gives the
paper's arm the ranges of :mod:`~arm4dof.assets.human_limits`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco

from arm4dof.errors import ModelError, ModelFileError, UsageError

from . import load_model, model_path
from .human_limits import HUMAN_RANGES_DEG, joint_ranges_rad, with_joint_ranges
from .motors import Datasheet, attach_motors, load_datasheet

__all__ = ["JOINT_LIMITS", "ModelSource", "build_model", "is_paper_model", "scale_motors", "task_site"]

#: Values of ``joint_limits``: the model's own ranges (``"model"``; the paper's arm has none) or
#: :data:`~arm4dof.assets.human_limits.HUMAN_RANGES_DEG` (``"human"``, the paper's arm).
JOINT_LIMITS = ("model", "human")


def is_paper_model(path: str | Path | None) -> bool:
    """Whether ``path`` is the shipped arm (None, or the same file)."""
    if path is None:
        return True
    try:
        return Path(path).resolve().samefile(model_path())
    except OSError:
        return False


def build_model(path: str | Path | None = None, *, motors: Datasheet | None = None,
                joint_limits: str = "model") -> mujoco.MjModel:
    """Compile the model of ``path`` (None: the shipped arm) with the changes asked for.

    Raises:
        ModelFileError: If the file is missing or does not compile (with MuJoCo's message).
        ModelError: If ``joint_limits="human"`` is asked of another model than the shipped arm.
        ConfigFileError: If the datasheet does not fit the model.
        UsageError: On an unknown ``joint_limits``.
    """
    if joint_limits not in JOINT_LIMITS:
        raise UsageError(f"joint_limits must be one of {list(JOINT_LIMITS)}, got {joint_limits!r}")
    if motors is None and joint_limits == "model":
        return load_model(path)
    file = model_path() if path is None else Path(path)
    load_model(file)  # the file's own errors first, with their messages
    spec = mujoco.MjSpec.from_file(str(file))
    if motors is not None:
        attach_motors(spec, motors)
    if joint_limits == "human":
        if not is_paper_model(file):
            raise ModelError(f"joint_limits='human' is the paper's arm with human shoulder and elbow ranges; "
                             f"{file} is another model (its own ranges: joint_limits='model')")
        with_joint_ranges(spec, joint_ranges_rad(HUMAN_RANGES_DEG))
    try:
        return spec.compile()
    except ValueError as exc:
        raise ModelFileError(f"{file} does not compile with the changes asked for: {exc}") from exc


def scale_motors(model: mujoco.MjModel, motor_scale: float) -> mujoco.MjModel:
    """``model`` (changed in place and returned) with its motors' R, K and torque limit multiplied by ``motor_scale``.

    R and K are ``actuator_gainprm[:, 0:2]``; the torque limit is ``actuator_forcerange`` (motor side,
    K i_max, so it follows K). A campaign's ``motor_scale`` axis builds its models so, and a log of such a
    run is replayed on a model scaled the same way.

    Raises:
        UsageError: If ``motor_scale`` is not finite and > 0.
    """
    if not math.isfinite(motor_scale) or motor_scale <= 0:
        raise UsageError(f"motor_scale must be finite and > 0, got {motor_scale}")
    model.actuator_gainprm[:, 0:2] *= motor_scale
    model.actuator_forcerange[:] *= motor_scale
    return model


def task_site(model: mujoco.MjModel, site: str | None = None) -> str:
    """The task site: ``site`` if given (the controllers' ``Robot`` checks it), else ``"H"`` if the model
    has it (the paper's arm), else the model's only site.

    Raises:
        ModelError: If none is given and the model has no site, or several and none named ``H``.
    """
    if site is not None:
        if not isinstance(site, str):
            raise ModelError(f"site must be a site's name (a string), got {site!r}")
        return site
    names = [model.site(i).name for i in range(model.nsite)]
    if "H" in names:
        return "H"
    if len(names) == 1 and names[0]:
        return names[0]
    if not names:
        raise ModelError("the model has no site: add a <site> at the tip to track")
    raise ModelError(f"the model has sites {names}: name the tip with --site (or site=...)")


@dataclass(frozen=True)
class ModelSource:
    """Where a run's model comes from: an MJCF file (None: the shipped arm), the task site (None:
    :func:`task_site`), a motor datasheet file to attach (:mod:`~arm4dof.assets.motors`) and the joint
    ranges (:data:`JOINT_LIMITS`)."""

    path: Path | None = None
    site: str | None = None
    motors_file: Path | None = None
    joint_limits: str = "model"

    @property
    def paper(self) -> bool:
        """Whether this is the paper's arm (its reach is eq 90)."""
        return is_paper_model(self.path)

    def build(self) -> tuple[mujoco.MjModel, str]:
        """The compiled model and its task site (the errors of :func:`build_model` and :func:`task_site`)."""
        motors = None if self.motors_file is None else load_datasheet(self.motors_file)
        model = build_model(self.path, motors=motors, joint_limits=self.joint_limits)
        return model, task_site(model, self.site)

    def record(self, site: str) -> dict[str, Any]:
        """The provenance entries of this choice, with the site resolved."""
        return {"model_file": str(self.path or "assets/arm4dof.xml"), "site": site,
                "attach_motors": None if self.motors_file is None else str(self.motors_file),
                "joint_limits": self.joint_limits}
