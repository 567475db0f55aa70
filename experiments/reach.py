"""One closed-loop run of the paper's reach (eqs 90-91) with a named controller.

Shared by ``arm4dof run`` and the experiments built on it; it composes the
layers below and holds no math of its own.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.base import Reference
from arm4dof.controllers.errors import ControllerInputError
from arm4dof.envs.core.simulate import Rollout, consistent_start, simulate
from arm4dof.envs.core.trajectory import HumanLikeReach

__all__ = ["ReachRun", "run_reach", "controller_options"]


@dataclass
class ReachRun:
    """A finished run: the per-step log, the final joint angles and the summary."""

    rollout: Rollout
    q_final_rad: np.ndarray
    summary: dict[str, Any]


def controller_options(name: str, weights: str | None) -> tuple[dict[str, Any], str]:
    """Keyword options for ``controllers.make`` and the name of the weight actually used.

    Raises:
        ControllerInputError: If ``weights`` is given for a criterion without synergy weights.
    """
    params = inspect.signature(controllers.controller_class(name)).parameters
    if "weights" in params:
        return {"weights": weights or "model"}, weights or "model"
    if weights is not None:
        raise ControllerInputError(f"controller {name!r} has no synergy weights; drop --weights")
    return {}, "synergy constraint" if name == "extended_jacobian" else "identity"


def run_reach(name: str, *, weights: str | None = None, duration_s: float = 1.0,
              model_file: Path | None = None, reach: HumanLikeReach | None = None,
              horizon_s: float | None = None, on_step=None, mcap_path: Path | None = None,
              record_options: dict[str, Any] | None = None) -> ReachRun:
    """Simulate the reach closed loop in MuJoCo with the DC motors and summarise it.

    Args:
        name: Controller name (see ``controllers.CONTROLLERS``).
        weights: ``"model"`` or ``"paper"`` for the synergy criteria; ``None`` for the default.
        duration_s: Duration T of the reach [s].
        horizon_s: Simulated time [s]; default T (a shorter horizon truncates the same reach).
        model_file: MJCF file; default the shipped arm.
        reach: Task reference; default the paper's, with duration ``duration_s``.
        on_step: Optional per-step callback ``(state, result)``.
        mcap_path: Record the run to this MCAP file (``arm4dof.envs.logs.recorder.record_run``).
        record_options: Keyword options of ``arm4dof.envs.logs.recorder.Recorder`` (image rate, cameras, ...).
    """
    if not np.isfinite(duration_s) or duration_s <= 0:
        raise ValueError(f"duration_s must be finite and > 0, got {duration_s}")
    model = load_model(model_file)
    options, weight_name = controller_options(name, weights)
    ctrl = controllers.make(name, controllers.Robot(model), **options)
    reach = reach or HumanLikeReach(duration_s=duration_s)
    data = mujoco.MjData(model)
    consistent_start(ctrl, data, Reference(*reach(0.0)))
    start = time.perf_counter()
    horizon = duration_s if horizon_s is None else horizon_s
    if not np.isfinite(horizon) or horizon <= 0:
        raise ValueError(f"horizon_s must be finite and > 0, got {horizon}")
    if mcap_path is None:
        rollout = simulate(ctrl, data, reach=reach, duration_s=horizon, on_step=on_step)
    else:
        from arm4dof.envs.logs.recorder import record_run, run_metadata

        meta = run_metadata(model, controller=name, weights=weight_name, duration_s=float(duration_s),
                            horizon_s=float(horizon), model_file=str(model_file or "assets/arm4dof.xml"))
        rollout = record_run(mcap_path, ctrl, data, reach=reach, duration_s=horizon, metadata=meta,
                             on_step=on_step, controller_name=name, **(record_options or {}))
    wall = time.perf_counter() - start
    q_final = data.qpos[ctrl.robot.qpos_index].copy()
    final_err = float(np.linalg.norm(reach(data.time)[0] - data.site_xpos[ctrl.robot.site_id]))
    err = np.append(rollout.tip_error_m, final_err)
    summary = {
        "controller": name, "weights": weight_name, "duration_s": float(duration_s),
        "q_final_rad": q_final.tolist(),
        "max_tip_error_m": float(err.max()), "rms_tip_error_m": float(np.sqrt(np.mean(err**2))),
        "peak_torque_nm": np.abs(rollout.torque_nm).max(axis=0).tolist(),
        "peak_voltage_v": np.abs(rollout.voltage_v).max(axis=0).tolist(),
        "electrical_energy_j": rollout.electrical_energy_j,
        "saturated_steps": int(rollout.saturated.any(axis=1).sum()),
        "wall_time_s": wall,
    }
    return ReachRun(rollout=rollout, q_final_rad=q_final, summary=summary)
