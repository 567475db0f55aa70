"""A signal stops the command; it is never taken for a failed run.

A campaign run in this process (``--workers 0``) isolates failing runs by catching ``Exception``:
an interrupt that another exception wraps (a ``SystemError`` from C code, a chained exception)
must still stop the chunk, not fail its runs.
"""

from __future__ import annotations

import signal

import pytest

from arm4dof.envs.core import Rollout
from arm4dof.errors import Interrupted
from arm4dof.experiments.campaign import batch_runner
from arm4dof.experiments.campaign.overlap import drive
from arm4dof.experiments.campaign.runspec import RunSpec
from arm4dof.interrupts import _Handler, interrupts_raised
from conftest import wrapped_keyboard_interrupt

def test_a_signal_raises_interrupted_at_once_and_the_handlers_are_restored() -> None:
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
    with interrupts_raised():
        handler = signal.getsignal(signal.SIGTERM)
        assert isinstance(handler, _Handler) and signal.getsignal(signal.SIGINT) is handler
        with pytest.raises(Interrupted) as caught:
            signal.raise_signal(signal.SIGTERM)
        assert caught.value.signum == signal.SIGTERM
    assert {sig: signal.getsignal(sig) for sig in before} == before


def test_a_bare_keyboard_interrupt_is_reported_as_the_signal_received(capsys) -> None:
    """A library that caught the Interrupted and raised a KeyboardInterrupt of its own (Ray's ray.wait) does not
    turn a SIGTERM into SIGINT; a later block does not inherit an earlier block's signal."""
    from arm4dof.experiments.cli import _interrupted
    from arm4dof.interrupts import received_signal

    with interrupts_raised():
        with pytest.raises(Interrupted):
            signal.raise_signal(signal.SIGTERM)
        assert _interrupted("arm4dof x", KeyboardInterrupt()) == 143
    assert "interrupted by SIGTERM" in capsys.readouterr().err
    with interrupts_raised():
        assert received_signal() is None
        assert _interrupted("arm4dof x", KeyboardInterrupt()) == 130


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


def _import_interrupted(*_args, **_kwargs):
    """What a signal in ``import mujoco`` (pybind11's module init) leaves: an ImportError chained to it."""
    try:
        raise Interrupted(signal.SIGINT)
    except Interrupted as exc:
        raise ImportError("initialization failed") from exc


@pytest.mark.parametrize("where", ["parser", "command"])
def test_a_signal_in_an_import_ends_the_command_in_one_line_with_its_status(monkeypatch, capsys, where) -> None:
    """A signal while the parser or a command imports MuJoCo or pyarrow: 130 and one line, not a traceback."""
    from arm4dof.experiments import cli, cmd_campaign

    target, name = (cli, "version_text") if where == "parser" else (cmd_campaign, "load_spec")
    monkeypatch.setattr(target, name, _import_interrupted)
    assert cli.main(["campaign", "spec.toml"]) == 128 + signal.SIGINT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted by SIGINT" in err, err
