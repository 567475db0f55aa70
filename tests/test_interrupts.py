"""A signal that lands inside a kernel call stops the command; it is never taken for a failed run.

A campaign run in this process (``--workers 0``) isolates failing runs by catching ``Exception``.
A SIGTERM whose handler raised while numba boxed a kernel's results came out as a
``SystemError``: the run was recorded as failed and the campaign went on for as long as its runs
took (a 600 s run: more than 120 s after the signal, in ``benchmarks/kill_stress.py``).
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numba
import pytest
from numba.core import event

from arm4dof.envs.core import Rollout
from arm4dof.errors import Interrupted
from arm4dof.experiments.campaign import batch_runner
from arm4dof.experiments.campaign.overlap import drive
from arm4dof.experiments.campaign.runspec import RunSpec
from arm4dof.interrupts import _NUMBA_DIR, RETRY_S, _Handler, in_numba, interrupts_raised
from conftest import wrapped_keyboard_interrupt

NUMBA_FRAME = SimpleNamespace(f_code=SimpleNamespace(co_filename=str(Path(_NUMBA_DIR, "core", "serialize.py"))))
PLAIN_FRAME = SimpleNamespace(f_code=SimpleNamespace(co_filename=__file__))


def test_a_signal_inside_numba_is_raised_at_the_first_retry_outside_it() -> None:
    with interrupts_raised():
        handler = signal.getsignal(signal.SIGTERM)
        assert isinstance(handler, _Handler) and signal.getsignal(signal.SIGINT) is handler
        handler(signal.SIGTERM, NUMBA_FRAME)  # deferred: nothing raised here
        handler(signal.SIGALRM, NUMBA_FRAME)  # a retry still inside numba: deferred again
        with pytest.raises(Interrupted) as caught:
            time.sleep(50 * RETRY_S)  # the timer's SIGALRM arrives in plain Python
        assert caught.value.signum == signal.SIGTERM
        with pytest.raises(Interrupted):
            handler(signal.SIGINT, PLAIN_FRAME)  # outside numba: at once
        handler(signal.SIGALRM, PLAIN_FRAME)  # a late retry with nothing pending does nothing
    assert not isinstance(signal.getsignal(signal.SIGTERM), _Handler)  # restored


def test_a_frame_called_from_numba_counts_as_inside_it() -> None:
    """A compilation runs the standard library and llvmlite under numba's frames: deferred too."""
    called = SimpleNamespace(f_code=PLAIN_FRAME.f_code, f_back=NUMBA_FRAME)
    assert in_numba(called) and not in_numba(SimpleNamespace(f_code=PLAIN_FRAME.f_code, f_back=PLAIN_FRAME))


def test_a_signal_during_a_first_compilation_waits_until_numba_is_done() -> None:
    """The interrupt is raised after the compilation, never inside it (which left numba's
    compiler half-way, or lost the interrupt), and the kernel works."""
    @numba.njit(cache=False)
    def twice(x):
        return 2.0 * x

    class SignalDuringCompile(event.Listener):
        def on_start(self, ev):
            if ev.data["dispatcher"].py_func is twice.py_func:
                signal.getsignal(signal.SIGTERM)(signal.SIGTERM, sys._getframe())  # as if it came now

        def on_end(self, ev):
            pass

    with interrupts_raised():
        with event.install_listener("numba:compile", SignalDuringCompile()):
            assert twice(3.0) == 6.0  # compiled whole, nothing raised inside numba
        with pytest.raises(Interrupted) as caught:
            time.sleep(50 * RETRY_S)  # the next retry outside numba raises it
        assert caught.value.signum == signal.SIGTERM
    assert twice(4.0) == 8.0


def test_an_ignored_sigint_stays_ignored() -> None:
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with interrupts_raised():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            assert isinstance(signal.getsignal(signal.SIGTERM), _Handler)
    finally:
        signal.signal(signal.SIGINT, previous)


def _interrupted_run(self, *args, **kwargs):
    raise wrapped_keyboard_interrupt()


def test_an_interrupt_wrapped_by_a_kernel_call_stops_the_chunk_instead_of_failing_its_runs(monkeypatch) -> None:
    runs = [RunSpec(run_id=f"r{i}", controller="velocity", duration_s=0.01) for i in range(4)]
    assert [r["status"] for r in batch_runner.run_chunk(runs, nthread=1)] == ["ok"] * 4
    monkeypatch.setattr(Rollout, "run", _interrupted_run)
    for split in (False, True):  # one batch, and two overlapped halves
        with pytest.raises(KeyboardInterrupt):
            batch_runner.run_chunk(runs, nthread=2, split=split)


def test_drive_still_returns_a_real_failure() -> None:
    class Failing:
        def run(self, **kwargs):
            raise ValueError("a real failure")

    failures = drive([Failing()])
    assert isinstance(failures[0], ValueError)
    failures = drive([Failing(), Failing()])
    assert all(isinstance(f, ValueError) for f in failures)
