"""Run a chunk of campaign runs as rollouts on ``mujoco.batch.Batch`` with one vectorised controller.

All runs of a chunk share :attr:`RunSpec.group`, so they share the model, the
controller options and therefore one controller object per batch. A batch is a
:class:`~arm4dof.envs.core.rollout.Rollout` of a :class:`~arm4dof.envs.core.stepper.BatchStepper`
with the metrics sink and, for the runs the spec marks, the MCAP recorder as sinks on the
same batch: a logged run is never simulated twice. Each run lasts its own T; a batch
runs to its longest, and each run's metrics and log cover its own [0, T].

A chunk steps its runs in consecutive batches of at most :data:`BATCH_RUNS` (sizes within one
run of each other): big enough to share the loop's per-step Python among many arms, small enough
that a batch's ``MjData`` stay in cache from one step to the next; batches of one size step on one
reused ``Batch``, reset by each rollout's start. A chunk of :data:`MIN_SPLIT_RUNS` runs or more,
given two or more threads, runs instead as two halves driven from two Python threads
(:func:`run_chunk`), so that one half's control step overlaps the other's stepping (``Batch.step``
releases the GIL); there the control steps take turns on one GIL, and two big batches beat many
small ones. A run's numbers do not
depend on the batches it was stepped in.

**Failures stay in their run.** Every row has a ``status``, ``"ok"``, ``"diverged"`` or
``"failed"``, and an ``error`` text (empty when ok). A chunk whose controller cannot be built
(a bad option of the group) fails every run with that error. A batch that raises while it
steps is run again as two halves, and so on, until each run that raises is alone in its
batch: that run's row is ``"failed"`` with the exception's text and null metrics (its log, if it
has one, ends in an ``arm4dof.end`` record that names the exception), and every
other run's row is what it would have been in any batch. Controllers are built for batches
(:func:`make_controller`): a singular extended Jacobian is damped and flagged per member
instead of raising.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import functools
import inspect
import os
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from arm4dof import controllers
from arm4dof.assets.build import ModelSource, scale_motors, task_site
from arm4dof.envs.core import BatchStepper, MetricsSink, ReachTask, Rollout, StartNoise
from arm4dof.envs.core.model_reach import model_reach
from arm4dof.experiments.reach import controller_options
from arm4dof.envs.logs.provenance import jsonable
from arm4dof.interrupts import reraise_interrupt

from .chunk_logs import open_recorders
from .outcome import failed_row, finished_row
from .overlap import SWITCH_INTERVAL_S, drive, pieces as _pieces
from .runspec import RunSpec

__all__ = ["run_chunk", "scaled_model", "make_controller", "batch_options", "warm_up", "MIN_SPLIT_RUNS",
           "BATCH_RUNS", "SWITCH_INTERVAL_S"]


def scaled_model(motor_scale: float, source: ModelSource | None = None) -> mujoco.MjModel:
    """The model of ``source`` (default the shipped arm) with its motors scaled by ``motor_scale``
    (:func:`~arm4dof.assets.build.scale_motors`: R, K and the torque limit)."""
    return scale_motors((source or ModelSource()).build()[0], motor_scale)


def _reaches(robot: controllers.Robot, runs: list[RunSpec]) -> dict[str, Any]:
    """The ReachTask keywords of the runs: their points and durations, and for a model other than the
    paper's arm b = 0 and q0 by IK from its keyframe (:func:`~arm4dof.envs.core.model_reach.model_reach`); for the
    paper's arm with limits q0 inside the ranges (:func:`~arm4dof.envs.core.model_reach.inside_start`)."""
    out = {"start_m": [r.start_m for r in runs], "end_m": [r.end_m for r in runs],
           "duration_s": [r.duration_s for r in runs]}
    source = runs[0].model_source()
    if not source.paper:
        reaches = [model_reach(robot, paper=False, start_m=r.start_m, end_m=r.end_m) for r in runs]
        out.update(bump_m=reaches[0]["bump_m"], q0_rad=[r["q0_rad"] for r in reaches])
    elif robot.limits.any:  # the paper's arm with human ranges: each start strictly inside, as in arm4dof run
        out["q0_rad"] = [model_reach(robot, paper=True, start_m=r.start_m)["q0_rad"] for r in runs]
    return out


def make_controller(run: RunSpec, robot: controllers.Robot) -> controllers.Controller:
    """The run's controller: its name, weights, synergy weights w and gains, built for a batch
    (:func:`batch_options`)."""
    options, _ = controller_options(run.controller, run.weights)
    if run.w is not None:
        options["w"] = np.asarray(run.w, dtype=float)
    options.update(run.gains)
    options.update(batch_options(run.controller))
    return controllers.make(run.controller, robot, **options)


@functools.cache
def batch_options(controller: str) -> dict[str, str]:
    """Options a campaign sets on a controller that takes them: ``on_singular="damp"``, so that a
    singular J_EXT flags and damps its batch member instead of raising for the whole batch."""
    params = inspect.signature(controllers.controller_class(controller)).parameters
    return {"on_singular": "damp"} if "on_singular" in params else {}


def warm_up(runs: list[RunSpec]) -> None:
    """Do once, in the process that forks the workers, what each would otherwise do first: per model of
    ``runs`` (file, site, joint ranges, attached motors) its robot's reach range
    (:attr:`~arm4dof.controllers.robot.Robot.reach_range_m`, kept per geometry in the process, so every motor
    scale of it shares the search) and, when a run logs, the MCAP modules' import. A model that cannot be
    built is left to its chunks, which fail their runs with the reason."""
    for run in {(r.model_file, r.site, r.joint_limits, r.attach_motors): r for r in runs}.values():
        try:
            source = run.model_source()
            model = source.build()[0]
            controllers.Robot(model, site=task_site(model, source.site)).reach_range_m
        except Exception as exc:  # noqa: BLE001 - reported by the chunk itself
            reraise_interrupt(exc)
    if any(r.mcap for r in runs):
        import arm4dof.envs.logs.sink  # noqa: F401, PLC0415 - imported once before the fork


#: Smallest chunk that :func:`run_chunk` splits into two overlapped halves by default.
MIN_SPLIT_RUNS = 64

#: Most runs in one ``Batch``: a bigger chunk steps its runs as consecutive batches of at most this many
#: (:func:`~.overlap.pieces`). The loop's Python costs the same per step whatever B, so a batch should be
#: big, and small enough that its ``MjData`` stay in cache from one step to the next (``docs/performance.md``
#: has the figures per batch size, for two hosts).
BATCH_RUNS = 128

def _rollout(model: mujoco.MjModel, robot: controllers.Robot, runs: list[RunSpec], recorders: dict[str, Any],
             stepper: BatchStepper) -> tuple[Rollout, MetricsSink]:
    """The rollout of one batch of runs on ``stepper`` (of their number of simulations), with the metrics sink
    and the recorders of its logged runs."""
    h = model.opt.timestep
    task = ReachTask(timestep_s=h, batch_size=len(runs), **_reaches(robot, runs))
    metrics = MetricsSink.for_task(task, robot)  # applied currents, the unreachable flags
    logged = [(i, recorders[r.run_id]) for i, r in enumerate(runs) if r.run_id in recorders]
    if logged:
        from arm4dof.envs.logs.sink import McapSink  # the MCAP modules: only for a batch that logs

        logs = [McapSink(recorder, member=i, n_steps=int(task.n_steps[i])) for i, recorder in logged]
    else:
        logs = []
    rollout = Rollout(stepper, task, make_controller(runs[0], robot), sinks=[metrics, *logs],
                      noise=StartNoise(q_rad=[r.noise_rad for r in runs]), seeds=[r.seed for r in runs])
    return rollout, metrics


class _Steppers:
    """The chunk's batches, kept from one group of :func:`~.overlap.pieces` to the next: the k-th batch of a group
    with B runs on T threads steps on the same ``BatchStepper`` as the k-th of an earlier group with the same B
    and T (``Rollout.start`` resets every simulation of it, so a run's numbers do not depend on the reuse; a
    ``Batch`` takes milliseconds to make). A batch that failed gets a new one."""

    def __init__(self, model: mujoco.MjModel, robot: controllers.Robot) -> None:
        self.model, self.robot, self._kept = model, robot, {}

    def get(self, k: int, size: int, nthread: int) -> BatchStepper:
        key = (k, size, nthread)
        if key not in self._kept:
            self._kept[key] = BatchStepper(self.model, size, nthread=nthread, robot=self.robot)
        return self._kept[key]

    def drop(self, stepper: BatchStepper) -> None:
        self._kept = {key: kept for key, kept in self._kept.items() if kept is not stepper}


def run_chunk(runs: list[RunSpec], *, nthread: int = 0, split: bool | None = None,
              mcap_dir: str | None = None) -> list[dict[str, Any]]:
    """Simulate every run of a chunk in batches and return one row per run.

    **Batches.** Without ``split`` the runs are stepped in consecutive batches of at most
    :data:`BATCH_RUNS` (:func:`~.overlap.pieces`), one after another.

    **Overlap.** A control step is numpy work that holds the GIL; ``Batch.step`` is C work
    that releases it. With ``split`` the chunk runs as two halves, each on ``max(1, nthread - 1)``
    C threads and with its own controller, each driven by its own Python thread; a lock admits
    one at a time to its numpy phase, so that one half's numpy runs while the other steps. For
    the duration of the overlap the interpreter's switch interval is lowered to
    :data:`SWITCH_INTERVAL_S` (a thread whose step returns gets the GIL back sooner) and restored
    afterwards. Every batch runs the same loop on its own runs, so the numbers depend neither on
    the batches nor on the split (``docs/performance.md`` has the figures).

    **Failures** (an ``Exception``; an interrupt propagates) become ``"failed"`` rows as the
    module docstring says; a batch that fails does not stop the others.

    Args:
        runs: Runs that all share one :attr:`RunSpec.group`.
        nthread: C threads in all; 0 uses every CPU.
        split: Overlap two halves as above; by default when the chunk has at least
            :data:`MIN_SPLIT_RUNS` runs and ``nthread`` allows two threads.
        mcap_dir: Directory of the MCAP logs of the runs marked ``mcap`` (``<run_id>.mcap``).

    Returns:
        ``RunSpec.row()`` merged with the metrics, ``mcap_file``, ``status`` and ``error``, in the
        order of ``runs``.
    """
    if not runs:
        return []
    groups = {r.group for r in runs}
    assert len(groups) == 1, f"a chunk must share one RunSpec.group, got {len(groups)}"
    threads = nthread or os.cpu_count() or 1
    if split is None:
        split = len(runs) >= MIN_SPLIT_RUNS and threads >= 2
    try:
        source = runs[0].model_source()
        model = scaled_model(runs[0].motor_scale, source)
        robot = controllers.Robot(model, site=task_site(model, source.site))
        record = json.dumps(jsonable(make_controller(runs[0], robot).record()))  # the group's options: checked once
    except Exception as exc:  # noqa: BLE001 - recorded in every row of the chunk
        reraise_interrupt(exc)
        return [failed_row(run, exc) for run in runs]
    rows = _simulate(model, robot, runs, _Budget(nthread, threads, mcap_dir), split)
    for row in rows:
        row["controller_options"] = record  # every option the runs' controller was built with, W resolved
    return rows


@dataclasses.dataclass(frozen=True)
class _Budget:
    """What every batch of a chunk is given: C threads (``nthread`` for one batch, else shared by
    two halves out of ``threads``) and the MCAP directory."""

    nthread: int
    threads: int
    mcap_dir: str | None


def _simulate(model: mujoco.MjModel, robot: controllers.Robot, runs: list[RunSpec], budget: _Budget,
              split: bool) -> list[dict[str, Any]]:
    """The rows of ``runs``, stepped in the batches of :func:`~.overlap.pieces` (two halves with ``split``);
    a batch that raises is simulated again in smaller ones, a run that raises alone fails."""
    with contextlib.ExitStack() as stack:
        logged = [r for r in runs if r.mcap] if budget.mcap_dir else []
        recorders = open_recorders(stack, model, robot, logged, Path(budget.mcap_dir),
                                   make_controller(runs[0], robot).options()) if logged else {}
        size = len(runs) if split else BATCH_RUNS  # two overlapped halves share one GIL: big batches
        steppers = _Steppers(model, robot)
        outcomes = [outcome for group in _pieces(len(runs), size, split)
                    for outcome in _run_group(model, robot, runs, group, budget, recorders, steppers)]
        for s, _, failure in outcomes:  # a run that failed alone: its log's end record names the error
            if failure is not None and s.stop - s.start == 1 and runs[s.start].run_id in recorders:
                recorders[runs[s.start].run_id].close(failure)
    logs = {run_id: str(rec.path) for run_id, rec in recorders.items()}
    rows: list[dict[str, Any]] = []
    for s, metrics, failure in outcomes:
        part = runs[s]
        if failure is None:
            rows += [finished_row(run, m, logs.get(run.run_id)) for run, m in zip(part, metrics)]
        elif len(part) == 1:
            rows.append(failed_row(part[0], failure, logs.get(part[0].run_id)))
        else:
            rows += _simulate(model, robot, part, budget, split=True)
    return rows


def _run_group(model: mujoco.MjModel, robot: controllers.Robot, runs: list[RunSpec], group: list[slice],
               budget: _Budget, recorders: dict[str, Any], steppers: _Steppers
               ) -> list[tuple[slice, list | None, Exception | None]]:
    """Build and drive the batches of ``group`` (one, or two overlapped): per batch, its slice, its runs'
    metrics and what it raised (a run's task or start that the batch could not take fails that batch only)."""
    per_batch = budget.nthread if len(group) == 1 else max(1, budget.threads - 1)
    built: list[tuple[slice, Rollout, MetricsSink]] = []
    outcomes: list[tuple[slice, list | None, Exception | None]] = []
    for k, s in enumerate(group):
        try:
            stepper = steppers.get(k, s.stop - s.start, per_batch)
            built.append((s, *_rollout(model, robot, runs[s], recorders, stepper)))
        except Exception as exc:  # noqa: BLE001 - that batch fails, and is run again in smaller ones
            reraise_interrupt(exc)
            outcomes.append((s, None, exc))
    failures = drive([rollout for _, rollout, _ in built]) if built else []
    for (s, rollout, sink), failure in zip(built, failures):
        if failure is not None:
            steppers.drop(rollout.stepper)
        outcomes.append((s, sink.metrics() if failure is None else None, failure))
    return sorted(outcomes, key=lambda o: o[0].start)
