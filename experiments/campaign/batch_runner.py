"""Run a chunk of campaign runs closed loop on ``mujoco.batch.Batch`` with one vectorised controller.

All runs of a chunk share :attr:`RunSpec.group`, so they share the model, the
controller options and therefore one controller object per batch. One step, for
every simulation at once::

    State.from_batch -> controller(state, Reference(t)) -> ctrl = voltages -> Batch.step(stage=VEL)

which is :func:`envs.simulate.simulate` (``mj_step1 -> controller -> mj_step2``) batched:
``Batch.step(stage=mjSTAGE_VEL)`` leaves the position and velocity stages current at the
new state, as ``mj_step1`` does. With ``split=True`` the chunk runs as two halves on two
``Batch`` objects: while MuJoCo's C threads step one half (``Batch.step`` releases the GIL)
numpy computes the other half's controls. On the 2-core benchmark machine that overlap
did not pay (numpy and the stepping threads compete for the same two cores), so it is
off by default.

Each run lasts its own T; the chunk runs to the longest and each run's metrics
(:data:`~experiments.campaign.runspec.METRIC_KEYS`) cover its own [0, T], as
:func:`experiments.reach.run_reach` computes them for one simulation.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import mujoco
import numpy as np

import controllers
from assets import load_model
from experiments.reach import controller_options

from .chunk_sim import ChunkSim
from .runspec import RunSpec

__all__ = ["run_chunk", "scaled_model", "make_controller"]


def scaled_model(motor_scale: float) -> mujoco.MjModel:
    """The shipped arm with its motors' R, K and torque limit multiplied by ``motor_scale``.

    R and K are ``actuator_gainprm[:, 0:2]``; the torque limit is ``actuator_forcerange``
    (motor side, K i_max, so it follows K).
    """
    if not np.isfinite(motor_scale) or motor_scale <= 0:
        raise ValueError(f"motor_scale must be finite and > 0, got {motor_scale}")
    model = load_model()
    model.actuator_gainprm[:, 0:2] *= motor_scale
    model.actuator_forcerange[:] *= motor_scale
    return model


def make_controller(run: RunSpec, robot: controllers.Robot) -> controllers.Controller:
    """The run's controller: its name, weights, synergy weights w and gains."""
    options, _ = controller_options(run.controller, run.weights)
    if run.w is not None:
        options["w"] = np.asarray(run.w, dtype=float)
    options.update(run.gains)
    return controllers.make(run.controller, robot, **options)


def _halves(n: int, split: bool) -> list[slice]:
    """One slice for a small chunk, two halves otherwise."""
    if not split or n < 2:
        return [slice(0, n)]
    return [slice(0, n // 2), slice(n // 2, n)]


def run_chunk(runs: list[RunSpec], *, nthread: int = 0, split: bool = False) -> list[dict[str, Any]]:
    """Simulate every run of a chunk in a batch and return one row per run.

    Args:
        runs: Runs that all share one :attr:`RunSpec.group`.
        nthread: C threads of each ``Batch``; 0 uses every CPU.
        split: Step two half batches overlapped with the numpy work of the other half
            (default off; the numbers are the same either way).

    Returns:
        ``RunSpec.row()`` merged with the metrics, in the order of ``runs``.
    """
    if not runs:
        return []
    groups = {r.group for r in runs}
    assert len(groups) == 1, f"a chunk must share one RunSpec.group, got {len(groups)}"
    model = scaled_model(runs[0].motor_scale)
    robot = controllers.Robot(model)
    sims = [ChunkSim(model, robot, runs[s], make_controller(runs[0], robot), nthread=nthread)
            for s in _halves(len(runs), split)]
    n_steps = max(s.n_steps.max() for s in sims)
    if len(sims) == 1:
        _run_serial(sims[0], n_steps)
    else:
        _run_overlapped(sims, n_steps)
    metrics = [m for s in sims for m in s.metrics()]
    return [{**run.row(), **m} for run, m in zip(runs, metrics)]


def _run_serial(sim: ChunkSim, n_steps: int) -> None:
    """Control and step one batch in turn."""
    for k in range(n_steps):
        sim.control(k)
        sim.step()
    sim.observe(n_steps)


def _run_overlapped(sims: list[ChunkSim], n_steps: int) -> None:
    """Step one half on a worker thread while numpy computes the other half's controls."""
    a, b = sims
    with ThreadPoolExecutor(max_workers=1) as pool:
        a.control(0)
        for k in range(n_steps):
            stepping = pool.submit(a.step)
            b.control(k)
            stepping.result()
            stepping = pool.submit(b.step)
            if k + 1 < n_steps:
                a.control(k + 1)
            stepping.result()
    for s in sims:
        s.observe(n_steps)
