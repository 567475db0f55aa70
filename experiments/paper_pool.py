"""Worker processes for ``arm4dof paper``: its runs, figures and video frames side by side.

The paper run is many independent jobs: six criteria's runs (each with its MCAP log), the
second S's velocity run of eq 50's check, the open/closed-loop study's runs, two figures and
the video's frames. :class:`PaperPool` runs them in worker processes (by default one per
usable CPU, :func:`default_workers`), so that rendering and plotting never wait for a
simulation, nor a simulation for them; every job is the same function the serial path calls,
so the outputs are the same.

Workers are spawned unless the caller asks for a fork (``PaperPool(fork=True)``), which only a caller
that knows no GL context exists in its process may do: a forked child of a process whose GL driver
has started its threads (llvmpipe's rasterizers, from any library's context: MuJoCo's
``mujoco.Renderer``, Gymnasium's, arm4dof's) waits for them forever at its first render, and that
cannot be detected in general. ``arm4dof paper`` asks: it is a fresh process that creates its pool
before anything renders, so its workers inherit its imports and loaded kernels. A fork asked for is
still refused (spawned) when it is unsafe as far as arm4dof can see:
:func:`~arm4dof.experiments.campaign.backends.pool_context` (Linux, no other Python thread) or a GL
context arm4dof made in this process (:func:`~arm4dof.envs.render.gl_backend.gl_context_made`).
They never outlive the command: they are started with the campaign's guards
(:mod:`arm4dof.experiments.campaign.workers`: the parent-death signal and a watch on the
parent, SIGINT ignored outside a recording), and leaving the ``with`` block on an error or an
interrupt stops them at once. A worker keeps one renderer per view for its whole life
(:func:`~arm4dof.envs.render.offscreen.process_renderers`), both cameras' in one GL context: it is
set up once per process, not once per job or camera.
"""

from __future__ import annotations

import os
import signal
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import Any, Callable

from arm4dof.errors import Interrupted, WorkerError

__all__ = ["MAX_WORKERS", "POLL_S", "Job", "PaperPool", "default_workers"]

#: Longest time the parent waits for a job without waking [s]. A signal's Python handler runs in the main
#: thread only; the kernel may deliver the signal to another thread (tqdm's, the pool's), and a wait on a
#: lock without a timeout would then hold the handler back until that job was done.
POLL_S = 0.05

#: How often a stopping pool sends its workers SIGTERM again [s]: long enough for an interrupted recording
#: to be in its close (which holds further signals) before the next one.
_RESEND_S = 0.25

#: Set in a worker once a job of it was interrupted: the worker was asked to stop, so it starts no more jobs.
_stopping = False

#: Bytes of a job's name in the pool's record of running jobs (one slot per worker, shared memory).
_NAME_BYTES = 96

#: In a worker: the pool's shared record and this worker's slot in it (set by :func:`_init`).
_record: Any = None
_slot = 0


#: Most worker processes of the paper run (``--workers``).
MAX_WORKERS = 64


def default_workers() -> int:
    """One worker per CPU this process may use (its affinity mask).

    The load average is not consulted: it is a minute-long average that counts this command's own
    previous runs and workers, so on an idle machine it would make the next run serial. On a machine
    that other work keeps busy, ``--workers 1`` spares the second worker's set-up (its GL contexts).
    """
    from arm4dof.experiments.campaign.backends import usable_cpus

    return max(1, min(MAX_WORKERS, len(usable_cpus())))


def _init(record: Any, counter: Any, *initargs: Any) -> None:
    """Worker initializer: this worker's slot in ``record`` (the next of ``counter``), the campaign's guards,
    and one llvmpipe thread per worker (the workers already fill the CPUs) unless the user chose a number."""
    from arm4dof.experiments.campaign.workers import init_worker

    global _record, _slot
    with counter.get_lock():
        _record, _slot = record, counter.value % (len(record) // _NAME_BYTES)
        counter.value += 1
    os.environ.setdefault("LP_NUM_THREADS", "1")
    init_worker(*initargs)


def _mark(name: str) -> None:
    """Record in this worker's slot the job it is running ("" for none)."""
    if _record is not None:
        start = _slot * _NAME_BYTES
        _record[start:start + _NAME_BYTES] = name.encode()[:_NAME_BYTES].ljust(_NAME_BYTES, b"\0")


def _running(record: Any) -> list[str]:
    """The names of the jobs the workers are running, from the pool's shared ``record``."""
    names = (bytes(record[i:i + _NAME_BYTES]).rstrip(b"\0") for i in range(0, len(record), _NAME_BYTES))
    return [name.decode(errors="replace") for name in names if name]


def _run_job(fn: Callable[..., Any], args: tuple, kwargs: dict, name: str) -> Any:
    """A job in a worker: ``fn(*args, **kwargs)``, recorded as running under ``name`` meanwhile, unless an
    earlier job of this worker was interrupted (:func:`~arm4dof.experiments.campaign.workers.stop_workers`'
    SIGTERM reached a recording, which closed its log and raised): then this queued job does not start."""
    global _stopping
    if _stopping:
        raise Interrupted(signal.SIGTERM)
    _mark(name)
    try:
        return fn(*args, **kwargs)
    except KeyboardInterrupt:
        _stopping = True
        raise
    finally:
        _mark("")


def _brief(args: tuple) -> str:
    """A job's first argument when it is a name (a criterion's), for messages."""
    return f"({args[0]!r})" if args and isinstance(args[0], str) else ""


class Job:
    """A job's future, waited for in steps of :data:`POLL_S` so that a signal to this process stops the wait."""

    def __init__(self, future: Future, name: str = "a job", running: Callable[[], list[str]] = list) -> None:
        self._future, self.name, self._running = future, name, running

    def result(self) -> Any:
        """The job's result (or its exception, raised here).

        Raises:
            WorkerError: If a worker process ended without a result (killed, say): the pool is then broken.
                The message names the jobs the workers were running then (not this job, which may only
                have been queued).
        """
        while True:
            try:
                return self._future.result(timeout=POLL_S)
            except TimeoutError:
                continue
            except BrokenProcessPool:
                raise WorkerError(_broken_message(self._running())) from None

    def cancel(self) -> bool:
        """Drop the job if it has not started."""
        return self._future.cancel()

    def done(self) -> bool:
        """Whether the job has ended."""
        return self._future.done()


def _broken_message(running: list[str]) -> str:
    """What :class:`WorkerError` says when a worker ended with ``running`` (job names) in progress."""
    jobs = ", ".join(running) if running else "a job"
    verb = "were" if len(running) > 1 else "was"
    return (f"a worker process ended (killed?) while {jobs} {verb} running, so the run stopped; an MCAP log "
            "left without its summary is for `arm4dof recover`, and a new run writes every output again")


class PaperPool:
    """A process pool for the paper run's jobs; a context manager.

    Args:
        workers: Worker processes, 1 to :data:`MAX_WORKERS`.
        fork: Fork the workers instead of spawning them; only for a caller that guarantees no GL context
            exists in this process (see the module docstring). Refused (spawn) when
            :func:`~arm4dof.envs.render.gl_backend.gl_context_made` or ``pool_context()`` rule it out;
            :attr:`start_method` says which was used.

    Raises:
        UsageError: On a worker count out of range.
    """

    def __init__(self, workers: int | None = None, *, fork: bool = False) -> None:
        from arm4dof.controllers.errors import check_int_in
        from arm4dof.envs.render.gl_backend import gl_context_made
        from arm4dof.experiments.campaign.backends import pool_context
        from arm4dof.experiments.campaign.workers import ParentWatch

        self.workers = check_int_in("workers", default_workers() if workers is None else workers, 1, MAX_WORKERS,
                                    shown=f"1..{MAX_WORKERS}")
        context = pool_context() if fork and not gl_context_made() else get_context("spawn")
        self.start_method = context.get_start_method()  # "fork" or "spawn"
        self._watch = ParentWatch(fork=context.get_start_method() == "fork")
        self._record = context.RawArray("c", self.workers * _NAME_BYTES)  # the job each worker runs
        initargs = (self._record, context.Value("i", 0), *self._watch.initargs())
        self._pool: ProcessPoolExecutor | None = ProcessPoolExecutor(
            max_workers=self.workers, mp_context=context, initializer=_init, initargs=initargs)

    def submit(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Job:
        """Run ``fn(*args, **kwargs)`` in a worker; the first call starts the workers."""
        from arm4dof.experiments.campaign.workers import signals_held

        if self._pool is None:
            raise RuntimeError("submit() after the pool was closed")
        name = f"{fn.__name__}{_brief(args)}"
        with signals_held():  # the first submit forks the workers
            return Job(self._pool.submit(_run_job, fn, args, kwargs, name), name, lambda: _running(self._record))

    def close(self, *, stop: bool = False) -> None:
        """Wait for the jobs in flight and end the workers; ``stop``: drop the queued jobs and end
        the workers now (an error or an interrupt). Idempotent."""
        from arm4dof.experiments.campaign.workers import stop_workers

        if self._pool is None:
            return
        pool, self._pool = self._pool, None
        if stop:  # the workers first: shutdown() forgets them
            stop_workers(pool, resend_s=_RESEND_S)
        pool.shutdown(wait=True, cancel_futures=True)
        self._watch.close()

    def __enter__(self) -> "PaperPool":
        return self

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        self.close(stop=exc is not None)
