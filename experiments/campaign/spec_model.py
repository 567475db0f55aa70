"""The model of a campaign (``[campaign] model``, ``site``, ``joint_limits``, ``attach_motors``), checked when the
spec is parsed.

Every run of a campaign simulates one model, the shipped arm unless ``model`` names an MJCF file
(a path relative to the directory the campaign runs in, as on the command line). Its runs'
``attach_motors`` names a motor datasheet (TOML, a path like ``model``'s) whose dcmotors replace the
model's actuators, as ``arm4dof run --attach-motors`` does. Its runs'
default reach is the model's (:func:`~arm4dof.envs.core.model_reach.model_reach`): for another
model, from the site at its first keyframe 0.2 m along (1, 1, -1)/sqrt 3; ``w`` has one entry per
joint. The model's fields enter every run (and so its id) only when the spec sets them, so a spec
of the shipped arm keeps its run ids.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from arm4dof import controllers
from arm4dof.assets.build import JOINT_LIMITS, ModelSource
from arm4dof.envs.core.model_reach import model_reach
from arm4dof.errors import Arm4dofError

from .spec_expand import Axis
from .spec_values import N_JOINTS, SpecError, timestep_s

__all__ = ["model_axes"]


def model_axes(camp: dict[str, Any]) -> tuple[dict[str, Axis], int, float]:
    """The fixed axes the campaign table's model keys give every run (``model_file``, ``site``,
    ``joint_limits``, ``attach_motors`` when set, and, for a model other than the paper's arm, its default ``start_m`` and ``end_m``),
    the model's number of joints and its physics step h [s].

    Raises:
        SpecError: Naming the key, on a value of the wrong type or a model the criteria cannot drive.
    """
    keys = [k for k in ("model", "site", "joint_limits", "attach_motors") if k in camp]
    if not keys:
        return {}, N_JOINTS, timestep_s()
    for key in keys:
        if not isinstance(camp[key], str) or not camp[key]:
            raise SpecError(f"campaign.{key} must be a non-empty string, got {camp[key]!r}")
    if camp.get("joint_limits", "model") not in JOINT_LIMITS:
        raise SpecError(f"campaign.joint_limits must be one of {list(JOINT_LIMITS)}, got {camp['joint_limits']!r}")
    path = Path(camp["model"]) if "model" in camp else None
    motors = Path(camp["attach_motors"]) if "attach_motors" in camp else None
    source = ModelSource(path=path, site=camp.get("site"), joint_limits=camp.get("joint_limits", "model"),
                         motors_file=motors)
    try:
        model, site = source.build()
        robot = controllers.Robot(model, site=site)
    except Arm4dofError as exc:
        what = f" with campaign.attach_motors {str(motors)!r}" if motors is not None else ""
        raise SpecError(f"campaign.model {camp.get('model', 'assets/arm4dof.xml')!r}{what}: {exc}") from None
    axes = {"model_file": Axis(values=(None if path is None else str(path),)), "site": Axis(values=(camp.get("site"),)),
            "joint_limits": Axis(values=(source.joint_limits,))}
    if motors is not None:  # only when set, so that a spec without it keeps its run ids
        axes["attach_motors"] = Axis(values=(str(motors),))
    if not source.paper:
        reach = model_reach(robot, paper=False)
        axes.update(start_m=Axis(values=(reach["start_m"],)), end_m=Axis(values=(reach["end_m"],)))
    return axes, model.nv, float(model.opt.timestep)
