"""The batches a chunk is stepped in, two rollouts of one chunk overlapped on two Python threads, and the
outcome of each.

A control step is numpy work that holds the GIL; ``Batch.step`` is C work that releases it.
:func:`drive` runs two rollouts from two threads with a lock that admits one at a time to its
numpy phase, so that one's numpy runs while the other steps (``run_chunk`` in
:mod:`.batch_runner` says when a chunk is split). A rollout that raises an ``Exception`` is
reported, not re-raised, and the other runs on; an interrupt stops both and propagates.
"""

from __future__ import annotations

import sys
import threading

from arm4dof.envs.core import Rollout
from arm4dof.interrupts import interrupt_cause, reraise_interrupt

__all__ = ["SWITCH_INTERVAL_S", "pieces", "drive"]

#: ``sys.setswitchinterval`` while two halves overlap.
SWITCH_INTERVAL_S = 2e-4


def pieces(n: int, size: int, split: bool) -> list[list[slice]]:
    """The batches of a chunk of n runs, in the order they run: consecutive slices of at most ``size``
    runs (sizes within one of each other), each alone, or with ``split`` (and n >= 2) at least two, driven
    two at a time (an even number of them, unless there are fewer runs than that: then one batch a run).

    A failed batch of m >= 2 runs is run again with ``split``, so it always comes back in smaller ones.
    """
    count = max(1, -(-n // max(1, size)))
    if split and n >= 2:
        count = min(n, max(2, count + count % 2))
    bounds = [k * n // count for k in range(count + 1)]
    slices = [slice(a, b) for a, b in zip(bounds, bounds[1:])]
    step = 2 if split and n >= 2 else 1
    return [slices[k:k + step] for k in range(0, len(slices), step)]


def drive(rollouts: list[Rollout]) -> list[Exception | None]:
    """Run one rollout, or two overlapped (see the module docstring); per rollout, what it raised or None."""
    if len(rollouts) == 1:
        try:
            rollouts[0].run()
        except Exception as exc:  # noqa: BLE001 - the caller isolates the failing runs
            reraise_interrupt(exc)  # a signal that landed in a kernel call is not a failed run
            return [exc]
        return [None]
    return _overlapped(rollouts)


def _overlapped(rollouts: list[Rollout]) -> list[Exception | None]:
    """Drive each half from its own thread, numpy phases one at a time (see the module docstring).

    Returns what each half raised, or None: a half that raises an ``Exception`` lets the other
    finish; any other ``BaseException`` (an interrupt) stops both and is re-raised here.
    """
    lock, stop = threading.Lock(), threading.Event()
    failures: list[Exception | None] = [None, None]
    fatal: list[BaseException] = []

    def one(i: int) -> None:
        try:
            rollouts[i].run(lock=lock, stop=stop)
        except BaseException as exc:  # noqa: BLE001 - an Exception is returned, an interrupt re-raised
            cause = interrupt_cause(exc)
            if isinstance(exc, Exception) and cause is None:
                failures[i] = exc
            else:
                fatal.append(cause or exc)
                stop.set()

    interval = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    worker = threading.Thread(target=one, args=(1,), name="run_chunk-half-B", daemon=True)
    try:
        worker.start()
        one(0)
    except BaseException:  # an interrupt outside one(): the other half stops too
        stop.set()
        raise
    finally:
        worker.join()
        sys.setswitchinterval(interval)
    if fatal:
        raise fatal[0]
    return failures
