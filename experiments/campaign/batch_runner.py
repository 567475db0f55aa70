"""Run a chunk of campaign runs closed loop on ``mujoco.batch.Batch`` with one vectorised controller.

All runs of a chunk share :attr:`RunSpec.group`, so they share the model, the
controller options and therefore one controller object per batch. One step, for
every simulation at once::

    State.from_batch -> controller(state, Reference(t)) -> ctrl = voltages -> Batch.step(stage=VEL)

which is :func:`arm4dof.envs.core.simulate.simulate` (``mj_step1 -> controller -> mj_step2``) batched:
``Batch.step(stage=mjSTAGE_VEL)`` leaves the position and velocity stages current at the
new state, as ``mj_step1`` does. A chunk of :data:`MIN_SPLIT_RUNS` runs or more runs as two
halves on two ``Batch`` objects, each driven by its own thread, so that one half's numpy
work overlaps the other half's stepping (``Batch.step`` releases the GIL); see
:func:`run_chunk`.

Each run lasts its own T; the chunk runs to the longest and each run's metrics
(:data:`~arm4dof.experiments.campaign.runspec.METRIC_KEYS`) cover its own [0, T], as
:func:`arm4dof.experiments.reach.run_reach` computes them for one simulation.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import threading
from typing import Any

import mujoco
import numpy as np

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.experiments.reach import controller_options

from .chunk_sim import ChunkSim
from .runspec import RunSpec

__all__ = ["run_chunk", "warm_up", "scaled_model", "make_controller", "MIN_SPLIT_RUNS", "SWITCH_INTERVAL_S"]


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


#: Smallest chunk that :func:`run_chunk` splits into two overlapped halves by default.
MIN_SPLIT_RUNS = 64

#: ``sys.setswitchinterval`` while the two halves overlap (see :func:`run_chunk`).
SWITCH_INTERVAL_S = 2e-4


def _halves(n: int, split: bool) -> list[slice]:
    """One slice for a small chunk, two halves otherwise."""
    if not split or n < 2:
        return [slice(0, n)]
    return [slice(0, n // 2), slice(n // 2, n)]


def run_chunk(runs: list[RunSpec], *, nthread: int = 0, split: bool | None = None) -> list[dict[str, Any]]:
    """Simulate every run of a chunk in a batch and return one row per run.

    **Overlap.** A control step is numpy work that holds the GIL (state, reference,
    controller, metrics); ``Batch.step`` is C work that releases it. Run in turn, the cores
    sit idle during the numpy part. With ``split`` the chunk runs as two halves A and B, each
    on its own ``Batch`` (``max(1, nthread - 1)`` C threads: one core is left to numpy) and
    with its own controller, each driven by its own Python thread (the calling thread
    drives A, a worker thread B)::

        thread A:  [numpy A(k)] [ step A(k) .............. ] [numpy A(k+1)] [ step A(k+1) ...
        thread B:  .wait......  [numpy B(k)] [ step B(k) ............... ] [numpy B(k+1)] ...

    A lock admits one half at a time to its numpy phase (the GIL serialises them anyway;
    the lock keeps them from interleaving op by op, which makes both finish late and then
    step side by side, i.e. take turns again), so one half's numpy runs while the other
    half steps. Both cores are then busy: with numpy cost c and single-thread stepping
    cost s per simulation and step, a step of the chunk costs ``max(c, (c + s) / 2)`` per
    simulation against ``c + s / 2`` in turn, and raw stepping on two threads ``s / 2``, so
    the campaign reaches ``s / (c + s)`` of raw at best (c <= s). Measured on the 2-core
    benchmark machine for the velocity criterion at 512 runs a half, with the numpy
    controllers: c = 1.0-1.3 us, s = 2.8-3.0 us, plus 0.1-0.4 us of lock waits, i.e. about
    0.6 of raw; with the compiled kernels c is about 0.5 us and this split reaches 0.76-0.77
    (``bench_campaign.py --single-process``). The waits come from the coupling: at equal
    cycle lengths both halves often want the GIL at once. A campaign therefore runs one
    worker process per core by default, each calling this with ``nthread=1`` (no split),
    which reaches the same bound without the waits.

    **Switch interval.** A half whose ``Batch.step`` returns needs the GIL back to leave
    the call while the other half's numpy may hold it, and CPython makes a holder drop the
    GIL for a waiting thread only after ``sys.getswitchinterval()``: 5 ms by default,
    several whole numpy phases. For the duration of the overlap the interval is lowered to
    :data:`SWITCH_INTERVAL_S` and restored afterwards (it is process-wide). Measured side by
    side (1024 velocity runs, medians of 6): 0.57 of raw at 2e-4 s against 0.54 at 5 ms;
    5e-5, 1e-4, 5e-4 and 1e-3 s did no better than 2e-4 s; without the lock, 0.48-0.50
    whatever the interval, no better than taking turns.

    Every half runs the same code on its own runs, so the numbers do not depend on the split.

    Args:
        runs: Runs that all share one :attr:`RunSpec.group`.
        nthread: C threads in all; 0 uses every CPU.
        split: Overlap two halves as above; by default when the chunk has at least
            :data:`MIN_SPLIT_RUNS` runs and ``nthread`` allows two threads.

    Returns:
        ``RunSpec.row()`` merged with the metrics, in the order of ``runs``.
    """
    if not runs:
        return []
    groups = {r.group for r in runs}
    assert len(groups) == 1, f"a chunk must share one RunSpec.group, got {len(groups)}"
    threads = nthread or os.cpu_count() or 1
    if split is None:
        split = len(runs) >= MIN_SPLIT_RUNS and threads >= 2
    model = scaled_model(runs[0].motor_scale)
    robot = controllers.Robot(model)
    halves = _halves(len(runs), split)
    per_batch = nthread if len(halves) == 1 else max(1, threads - 1)
    sims = [ChunkSim(model, robot, runs[s], make_controller(runs[0], robot), nthread=per_batch) for s in halves]
    n_steps = max(s.n_steps.max() for s in sims)
    if len(sims) == 1:
        _run_serial(sims[0], n_steps)
    else:
        _run_overlapped(sims, n_steps)
    metrics = [m for s in sims for m in s.metrics()]
    return [{**run.row(), **m} for run, m in zip(runs, metrics)]


def warm_up(runs: list[RunSpec]) -> None:
    """Compile, or load from numba's cache, the kernels that chunks of these runs call.

    Steps two tiny chunks of each controller among ``runs`` that this process has not warmed
    up yet, one with a single reach and one with two (their reference arrays differ in
    layout, and numba compiles a kernel per layout). The first kernel call of a process
    costs numba's start, about 0.4 s with a warm cache (and a few seconds of compiling
    without one); a process that warms up before it forks its workers pays it once, and
    every worker inherits the machine code.
    """
    first: dict[str, RunSpec] = {}
    for run in runs:
        if run.controller not in _WARM:
            first.setdefault(run.controller, run)
    for run in first.values():
        h = scaled_model(run.motor_scale).opt.timestep
        a, b = (dataclasses.replace(run, run_id=f"warm-{i}", duration_s=2 * h, mcap=False) for i in range(2))
        run_chunk([a, b], nthread=1)  # one reach: its reference rows are broadcast views
        run_chunk([a, dataclasses.replace(b, duration_s=3 * h)], nthread=1)  # two: gathered rows
        _WARM.add(run.controller)


#: Controllers whose kernels this process has run (:func:`warm_up`).
_WARM: set[str] = set()


def _run_serial(sim: ChunkSim, n_steps: int, numpy_lock: threading.Lock | None = None,
                stop: threading.Event | None = None) -> None:
    """Control and step one batch in turn; with ``numpy_lock``, hold it for the numpy phases."""
    lock = numpy_lock or contextlib.nullcontext()
    for k in range(n_steps):
        with lock:
            if stop is not None and stop.is_set():
                return
            sim.control(k)
        sim.step()  # releases the GIL
    with lock:
        sim.observe(n_steps)


def _run_overlapped(sims: list[ChunkSim], n_steps: int) -> None:
    """Drive each half from its own thread, numpy phases one at a time (see :func:`run_chunk`)."""
    lock, stop = threading.Lock(), threading.Event()
    failures: list[BaseException] = []

    def drive(sim: ChunkSim) -> None:
        try:
            _run_serial(sim, n_steps, lock, stop)
        except BaseException as exc:  # noqa: BLE001 - re-raised by the calling thread
            failures.append(exc)
            stop.set()

    interval = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    worker = threading.Thread(target=drive, args=(sims[1],), name="run_chunk-half-B", daemon=True)
    try:
        worker.start()
        drive(sims[0])
    finally:
        worker.join()
        sys.setswitchinterval(interval)
    if failures:
        raise failures[0]
