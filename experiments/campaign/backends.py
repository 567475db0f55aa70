"""Where chunks run: in this process, in worker processes, or as Ray tasks.

Every backend runs :func:`run_chunk_task` on each chunk and yields
``(chunk, rows)`` as chunks finish, in completion order. A chunk that raises
stops the campaign (the chunks already finished stay in the dataset).

Local workers are processes, one per core by default, each stepping its chunk on
one MuJoCo thread in turn with its compiled control step: the cores never wait for
each other, where threads of one process would take turns on the GIL. They are
forked on Linux when this process runs no other Python thread (a forked worker
starts with every module imported and the kernels loaded by the runner's
``warm_up`` in this process), else spawned (each worker then imports the modules
and loads the kernels itself); see :func:`pool_context`. Start-up times are in
``docs/performance.md``. A worker never outlives this process, and SIGINT and SIGTERM
are this process's to handle (:mod:`~arm4dof.experiments.campaign.workers`).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from importlib import import_module
from multiprocessing import get_context
from multiprocessing.context import BaseContext
from typing import Any

from arm4dof.interrupts import reraise_interrupt

from .outdir import publish_logs, staged_logs
from .ray_connect import RAY_TIMEOUT_S, connect
from .runspec import RunSpec
from .spec_values import CampaignError
from .workers import ParentWatch, init_worker, signals_held, stop_workers

__all__ = ["BACKENDS", "DEFAULT_RUNNER", "RAY_TIMEOUT_S", "Chunk", "run_chunk_task", "execute", "init_ray",
           "pool_context", "usable_cpus"]

#: Backend names accepted by ``--backend``.
BACKENDS = ("local", "ray")

#: ``module:function`` that steps one chunk (``run_chunk(runs, *, nthread, mcap_dir) -> list[dict]``).
DEFAULT_RUNNER = "arm4dof.experiments.campaign.batch_runner:run_chunk"

#: A chunk: its id and its runs (all of one RunSpec.group).
Chunk = tuple[str, list[RunSpec]]


def run_chunk_task(runs: list[RunSpec], *, nthread: int, runner: str = DEFAULT_RUNNER,
                   mcap_dir: str | None = None) -> list[dict[str, Any]]:
    """Step one chunk with ``runner`` and return one row per run.

    The runner logs the chunk's MCAP runs into a staging directory in ``mcap_dir`` as it
    steps them; once it has returned, each complete log is moved to ``mcap_dir`` and its
    row's ``mcap_file`` points there (:mod:`~arm4dof.experiments.campaign.outdir`).

    Raises:
        RuntimeError: If the runner returns rows that do not match ``runs`` one to one.
    """
    module, name = runner.split(":")
    start = time.perf_counter()
    with staged_logs(mcap_dir, logged=any(r.mcap for r in runs)) as staging:
        rows = getattr(import_module(module), name)(runs, nthread=nthread, mcap_dir=staging)
        if [r.get("run_id") for r in rows] != [r.run_id for r in runs]:
            raise RuntimeError(f"{runner} returned {len(rows)} rows for {len(runs)} runs, or out of order")
        publish_logs(rows, staging, mcap_dir)
    wall_s = time.perf_counter() - start
    for row in rows:
        row["chunk_wall_time_s"] = wall_s
    return rows


def execute(chunks: Sequence[Chunk], *, backend: str, workers: int, nthread: int, runner: str = DEFAULT_RUNNER,
            mcap_dir: str | None = None, ray_address: str | None = None,
            ray_timeout_s: float = RAY_TIMEOUT_S) -> Iterator[tuple[Chunk, list[dict]]]:
    """Run every chunk on ``backend`` and yield each with its rows as it finishes.

    Args:
        chunks: ``(chunk_id, runs)`` pairs.
        backend: ``"local"`` (``workers`` processes; 0 runs in this process) or ``"ray"``.
        workers: Worker processes (local) or CPUs of a Ray instance this call starts.
        nthread: MuJoCo threads of each chunk's Batch.
        runner: ``module:function`` stepping a chunk.
        mcap_dir: Directory of the MCAP logs of the runs marked ``mcap``.
        ray_address: Address of an existing Ray cluster; default ``RAY_ADDRESS``, else a local instance.
        ray_timeout_s: Longest wait for that cluster to answer [s] (:func:`init_ray`).

    Closing the generator early (an interrupt, a failed chunk) stops the local workers at
    once (:func:`~.workers.stop_workers`) and cancels the Ray tasks.

    Raises:
        CampaignError: On a bad option, a missing Ray, an unreachable cluster, or a chunk that failed.
    """
    if backend not in BACKENDS:
        raise CampaignError(f"--backend must be one of {list(BACKENDS)}, got {backend!r}")
    if workers < 0 or nthread < 0:
        raise CampaignError(f"--workers and --threads must be >= 0, got {workers} and {nthread}")
    task = {"nthread": nthread, "runner": runner, "mcap_dir": mcap_dir}
    if backend == "ray":
        yield from _ray(chunks, task, workers=workers, address=ray_address, timeout_s=ray_timeout_s)
    elif workers == 0:
        for chunk in chunks:
            yield chunk, _guarded(chunk, lambda c=chunk: run_chunk_task(c[1], **task))
    else:  # never more processes than chunks: a fork of the pool starts every one of them at once
        yield from _processes(chunks, task, workers=max(1, min(workers, len(chunks))))


def _guarded(chunk: Chunk, call) -> list[dict]:
    """Call, turning a failure into a CampaignError that names the chunk."""
    try:
        return call()
    except CampaignError:
        raise
    except Exception as exc:
        reraise_interrupt(exc)
        raise CampaignError(f"chunk {chunk[0]} ({len(chunk[1])} runs from {chunk[1][0].run_id}) failed: "
                            f"{type(exc).__name__}: {exc}") from exc


def pool_context() -> BaseContext:
    """How local workers start: ``fork`` on Linux in a single-threaded process, else ``spawn``.

    A forked worker inherits the imported modules and starts at once; forking is safe
    only while no other thread could hold a lock the child needs, so any live Python
    thread (a notebook kernel's, a caller's) means ``spawn``, and so does any platform
    but Linux. Threads of C libraries are not Python threads: OpenBLAS stops its pool
    before a fork and starts it again on use, and MuJoCo's batch threads only wait
    between calls, on ``Batch`` objects the child never touches. The chunk code is the
    same either way, and so are the rows.
    """
    if sys.platform.startswith("linux") and threading.active_count() == 1:
        return get_context("fork")
    return get_context("spawn")


def usable_cpus() -> list[int]:
    """The CPUs this process may run on (its affinity mask, where the OS has one), sorted."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


def _warm_up(runner: str, chunks: Sequence[Chunk]) -> None:
    """Call the runner module's ``warm_up(runs)``, if it has one, on one run of each chunk."""
    warm = getattr(import_module(runner.split(":")[0]), "warm_up", None)
    if warm is not None:
        warm([runs[0] for _, runs in chunks if runs])


def _processes(chunks: Sequence[Chunk], task: dict, *, workers: int) -> Iterator[tuple[Chunk, list[dict]]]:
    """Worker processes (:func:`pool_context`); at most ``2 * workers`` chunks in flight.

    With at most one worker per usable CPU, each worker is pinned to a CPU of its own: a
    worker alternates between its numpy thread and MuJoCo's stepping thread, and left
    free the scheduler now and then runs two workers' threads on one CPU while the other
    idles, which makes chunk times spread (``docs/performance.md``).
    """
    context, cpus = pool_context(), usable_cpus()
    fork = context.get_start_method() == "fork"
    if fork:  # forked workers inherit what this process loaded
        _warm_up(task["runner"], chunks)
    pin = hasattr(os, "sched_setaffinity") and 1 < workers <= len(cpus)
    watch = ParentWatch(fork=fork)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=init_worker,
                               initargs=watch.initargs() + ((context.Value("i", 0), cpus) if pin else ()))
    todo, running, finished = list(reversed(chunks)), {}, False
    try:
        while todo or running:
            while todo and len(running) < 2 * workers:
                chunk = todo.pop()
                with signals_held():  # a submit may fork the workers
                    running[pool.submit(run_chunk_task, chunk[1], **task)] = chunk
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                chunk = running.pop(future)
                yield chunk, _guarded(chunk, future.result)
        finished = True
    finally:
        if not finished:  # interrupted, a chunk failed, or the caller stopped: the chunks in flight are dropped
            stop_workers(pool)
        pool.shutdown(wait=True, cancel_futures=True)
        watch.close()


def _ray(chunks: Sequence[Chunk], task: dict, *, workers: int, address: str | None,
         timeout_s: float = RAY_TIMEOUT_S) -> Iterator[tuple[Chunk, list[dict]]]:
    """Ray tasks, one per chunk, on an existing cluster or a local instance started here."""
    try:
        import ray
    except ImportError:
        raise CampaignError("--backend ray needs the ray package: pip install 'ray[default]'") from None
    started = not ray.is_initialized()
    if started:
        init_ray(address=address or os.environ.get("RAY_ADDRESS"), workers=workers, timeout_s=timeout_s)
    remote = ray.remote(num_cpus=max(1, task["nthread"]))(run_chunk_task)
    pending = {remote.remote(chunk[1], **task): chunk for chunk in chunks}
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            chunk = pending.pop(done[0])
            yield chunk, _guarded(chunk, lambda ref=done[0]: ray.get(ref))
    finally:
        if started:  # ends every task of the instance started here; no cancel (see _cancel_unfinished)
            ray.shutdown()
        elif pending:
            _cancel_unfinished(ray, list(pending))


def _cancel_unfinished(ray: Any, refs: list) -> None:
    """Cancel the tasks of ``refs`` that have not finished: a forced cancel of a task whose reply is on its way
    trips an internal check of Ray's core (2.61), which aborts this process with a stack dump."""
    _, running = ray.wait(refs, num_returns=len(refs), timeout=0)
    for ref in running:
        ray.cancel(ref, force=True)


def init_ray(*, address: str | None = None, workers: int = 2, timeout_s: float = RAY_TIMEOUT_S) -> None:
    """Connect to ``address`` within ``timeout_s`` [s] (:func:`~.ray_connect.connect`), or start a
    small local instance whose workers import this project.

    A campaign that finds Ray already initialised uses that session and leaves it running.

    This process's SIGINT and SIGTERM handlers are put back afterwards (:func:`_signals_kept`): ``ray.init``
    replaces them (a local instance's SIGTERM handler exits with status 1; a connection installs a C handler
    that prints a stack dump), and a campaign's interrupt must stay one line with its own exit status.

    Raises:
        CampaignError: If the cluster at ``address`` has not answered within ``timeout_s``.
    """
    import ray

    with _signals_kept():
        if address:
            connect(address, timeout_s=timeout_s, log_to_driver=False)
            return
        ray.init(num_cpus=max(1, workers or 2), include_dashboard=False, log_to_driver=False)


@contextlib.contextmanager
def _signals_kept() -> Iterator[None]:
    """On leaving, the SIGINT and SIGTERM handlers (set from Python) are those of the block's start, installed
    again even if unchanged at the Python level (a C library may have replaced them); off the main thread
    nothing is done."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    kept = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for signum, handler in kept.items():
            if handler is not None:  # None: installed outside Python, nothing to restore
                signal.signal(signum, handler)
