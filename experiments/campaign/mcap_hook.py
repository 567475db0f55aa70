"""The hook that logs a campaign run to MCAP (the runs a spec marks with ``campaign.mcap``).

:func:`run_chunk_task` calls :func:`record_mcap` in the worker, after the chunk
was stepped, once for every run with ``RunSpec.mcap``; what it returns is the
row's ``mcap_file`` column (``None``: not logged).

The run is simulated again, alone, on the single-``MjData`` path with the
recorder: the same motor-scaled model (``scaled_model``), controller
(``make_controller``) and start (``initial_q`` and the controller's start
velocity) as in the batch. ``tests/test_batch_runner.py`` shows that both paths
give the same run to 1e-9, so the log shows exactly the run of its row.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from arm4dof import controllers
from arm4dof.controllers.base import Reference
from arm4dof.envs.logs.recorder import record_run, run_metadata
from arm4dof.envs.core.simulate import consistent_start
from arm4dof.envs.core.trajectory import PAPER_BUMP_M, HumanLikeReach

from .batch_runner import make_controller, scaled_model
from .chunk_sim import initial_q
from .runspec import RunSpec

__all__ = ["record_mcap"]


def record_mcap(run: RunSpec, path: Path, *, image_rate_hz: float = 0.0) -> str | None:
    """Log one run to ``path`` as MCAP.

    Args:
        run: The run (``run.mcap`` is true).
        path: File to write (its directory is created).
        image_rate_hz: Camera image rate [Hz]; 0 (default) logs no images.

    Returns:
        The file written.
    """
    model = scaled_model(run.motor_scale)
    robot = controllers.Robot(model)
    ctrl = make_controller(run, robot)
    data = mujoco.MjData(model)
    data.qpos[:] = initial_q(robot, [run])[0]
    reach = HumanLikeReach(np.asarray(run.start_m, float), np.asarray(run.end_m, float), run.duration_s,
                           PAPER_BUMP_M)
    consistent_start(ctrl, data, Reference(*reach(0.0)))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = run_metadata(model, controller=run.controller, weights=str(run.weights or "n/a"), seed=run.seed,
                        run_id=run.run_id, duration_s=run.duration_s, motor_scale=run.motor_scale,
                        noise_rad=run.noise_rad, gains=run.row()["gains"])
    record_run(path, ctrl, data, reach=reach, duration_s=run.duration_s, metadata=meta,
               controller_name=run.controller, image_rate_hz=image_rate_hz)
    return str(path)
