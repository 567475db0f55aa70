"""The MCAP logs of a chunk's runs marked ``mcap``: one open recorder per run, fed by the batch that steps it."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import mujoco

from arm4dof import controllers
from arm4dof.envs.core import START_RULE, StartNoise
from arm4dof.envs.core.model_reach import model_reach
from arm4dof.envs.core.start import start_rule_text

from .runspec import RunSpec

__all__ = ["open_recorders"]


def open_recorders(stack: contextlib.ExitStack, model: mujoco.MjModel, robot: controllers.Robot,
                   logged: list[RunSpec], mcap_dir: Path, options: dict[str, Any]) -> dict[str, Any]:
    """``{run_id: recorder}``: an open recorder per run of ``logged`` writing ``mcap_dir/<run_id>.mcap``, closed by
    ``stack``; one flush thread serves them all.

    Each log's metadata is its run's provenance record: the chunk's controller ``options``, the
    start rule with the run's noise (``noise_rad`` as sigma_q), the run's seed, id and swept parameters, eq 90's
    bump b (the model's, :func:`~arm4dof.envs.core.model_reach.model_reach`: a campaign does not sweep it), and
    its model as ``arm4dof run`` records it (``model_file``, ``site``, ``attach_motors``, ``joint_limits``; with
    ``motor_scale``, what :func:`~arm4dof.envs.logs.log_model.log_model` needs to build it again).
    """
    from arm4dof.envs.logs.provenance import mcap_metadata, provenance
    from arm4dof.envs.logs.recorder import Recorder
    from arm4dof.envs.logs.recorder_safety import Flusher

    mcap_dir.mkdir(parents=True, exist_ok=True)
    base = provenance(model, controller=logged[0].controller, options=options, start_rule=START_RULE, seed=None)
    base["bump_m"] = list(model_reach(robot, paper=logged[0].model_source().paper)["bump_m"])
    out = {}
    for run in logged:
        record = {**base, "seed": run.seed, "run_id": run.run_id, "start_m": list(run.start_m),
                  "end_m": list(run.end_m), "duration_s": run.duration_s, "motor_scale": run.motor_scale,
                  "noise_rad": run.noise_rad, "start_rule": start_rule_text("consistent", StartNoise(q_rad=run.noise_rad)),
                  **run.model_source().record(robot.site_name)}
        out[run.run_id] = stack.enter_context(Recorder(
            mcap_dir / f"{run.run_id}.mcap", model, metadata=mcap_metadata(record), controller=run.controller,
            site=robot.site_name, chunk_size_bytes=64 * 1024, handle_signals=False, flush_in_background=False))
    stack.enter_context(Flusher(list(out.values())))
    return out
