"""The ``arm4dof`` command line: one module per subcommand, registered by name.

Each subcommand is a module ``arm4dof.experiments.cmd_<name>`` with two functions::

    add_parser(subparsers) -> argparse.ArgumentParser   # declare its options
    run(args) -> int                                      # do the work, return the exit code

Adding a subcommand is one entry in :data:`COMMANDS`.

Exit status of :func:`main`:

* 0: success.
* 1: a runtime failure: any :class:`~arm4dof.errors.Arm4dofError` whose ``exit_status`` is 1
  (a missing or corrupt file, a model that cannot be driven, a failed run), or an ``OSError``
  (an unreadable or unwritable path).
* 2: a usage error: a bad flag or value (argparse), or an ``Arm4dofError`` whose ``exit_status`` is 2.
* 128 + N: signal N stopped the command (SIGINT 130, SIGTERM 143). While :func:`main` runs both
  raise :class:`~arm4dof.errors.Interrupted` (:func:`arm4dof.interrupts.interrupts_raised`, which
  waits for a kernel call to finish boxing its results), so files are closed on the way out.
  Before :func:`main` runs, while Python starts and imports the package (this module imports
  nothing heavier; the commands are imported inside it), a signal gets Python's default
  handling: SIGINT a ``KeyboardInterrupt`` traceback, SIGTERM a silent end.

Every failure prints one line, ``arm4dof COMMAND: error: ...``, on stderr and no traceback.
With ``--json`` stdout carries exactly one JSON object: the command writes it to
``args.json_out`` (the real stdout), and while it runs ``sys.stdout`` points at stderr, so
any other line printed in the process lands on stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import importlib
import signal
import sys
from collections.abc import Sequence
from typing import NoReturn

from arm4dof.envs.render.gl_check import check_backend_name
from arm4dof.errors import Arm4dofError
from arm4dof.interrupts import interrupt_cause, interrupts_raised, received_signal
from arm4dof.version import __version__

__all__ = ["COMMANDS", "EXIT_OK", "EXIT_FAILURE", "EXIT_USAGE", "build_parser", "chosen_command", "main",
           "script_main", "version_text"]

#: Subcommands, in help order; ``"x"`` is the module ``arm4dof.experiments.cmd_x``.
COMMANDS: list[str] = ["model", "run", "paper", "campaign", "video", "inspect", "recover", "train", "arm7",
                       "optimal"]

#: Exit status of a success, of a runtime failure, and of a usage error (argparse uses 2 too).
EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2


#: What an interrupt comes wrapped in: a SystemError from C code that called back into Python when the handler
#: raised, an ImportError from an extension module whose initialisation it stopped (``import mujoco``).
WRAPPED_INTERRUPTS = (SystemError, ImportError)


def version_text() -> str:
    """What ``arm4dof --version`` prints: this package's version and MuJoCo's."""
    import mujoco

    return f"arm4dof {__version__} (MuJoCo {mujoco.__version__})"


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """Build the top-level parser with every registered subcommand, or with ``command``'s alone.

    Each subcommand's module is imported to declare its options, so :func:`main` builds only the one
    its arguments start with (:func:`chosen_command`): a campaign does not import the MCAP, paper or
    training modules. Without a command (``--help``, ``--version``, none, an unknown one) it builds all.
    """
    parser = argparse.ArgumentParser(
        prog="arm4dof",
        description="Human-like optimal control of a redundant 4-DOF arm (Lazarevic 2005) "
        "on MuJoCo with DC motors. Exit status: 0 success, 1 runtime failure, 2 usage error, "
        "128 + N when signal N stops a command.",
    )
    parser.add_argument("--version", action="version", version=version_text(),
                        help="print the arm4dof and MuJoCo versions and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                help="what to do; 'arm4dof COMMAND --help' describes each")
    for name in COMMANDS if command is None else [command]:
        module = importlib.import_module(f"arm4dof.experiments.cmd_{name}")
        module.add_parser(sub).set_defaults(run=module.run)
    return parser


def chosen_command(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` starts with, else ``None``.

    The top level has no option that takes a value, so a command name in first place is the
    command, and parsing never reaches another subcommand's parser: the one-command parser of
    :func:`build_parser` parses, fails and helps exactly as the full one does.
    """
    return argv[0] if argv and argv[0] in COMMANDS else None


def _one_line(exc: BaseException) -> str:
    """The exception's message with every run of whitespace (newlines too) made one space."""
    return " ".join(str(exc).split()) or type(exc).__name__


def _dispatch(args: argparse.Namespace) -> int:
    """Run the chosen command; with ``--json``, print-to-stdout goes to stderr while it runs."""
    args.json_out = sys.stdout
    try:
        if not getattr(args, "json", False):
            return int(args.run(args))
        with contextlib.redirect_stdout(sys.stderr):
            return int(args.run(args))
    except WRAPPED_INTERRUPTS as exc:
        interrupt = interrupt_cause(exc)
        if interrupt is None:
            raise
        raise interrupt from None


def _exit_code(exc: SystemExit) -> int:
    """The status of argparse's ``SystemExit`` (0 after --help or --version, 2 on a usage error)."""
    return exc.code if isinstance(exc.code, int) else (EXIT_OK if exc.code is None else EXIT_USAGE)


def _interrupted(prefix: str, exc: KeyboardInterrupt) -> int:
    """Say, in one line, which signal stopped the command and what the command noted on the way out (its
    ``__notes__``: a campaign's runs done); return 128 + its number: ``exc.signum``, else the signal last
    received (:func:`~arm4dof.interrupts.received_signal`; a library may re-raise it as a bare
    ``KeyboardInterrupt``), else SIGINT."""
    signum = int(getattr(exc, "signum", None) or received_signal() or signal.SIGINT)
    try:
        name = signal.Signals(signum).name
    except ValueError:
        name = f"signal {signum}"
    notes = "".join(f"; {_one_line(note)}" for note in getattr(exc, "__notes__", ()))
    print(f"{prefix}: interrupted by {name}{notes}", file=sys.stderr)
    return 128 + signum


def _run(argv: Sequence[str] | None) -> int:
    """Parse and run; map each failure the user can act on to one stderr line and its status."""
    try:
        check_backend_name()  # before anything imports MuJoCo, which fails on a MUJOCO_GL it does not know
    except Arm4dofError as exc:
        print(f"arm4dof: error: {_one_line(exc)}", file=sys.stderr)
        return int(exc.exit_status)
    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        args = build_parser(chosen_command(argv)).parse_args(argv)
    except SystemExit as exc:
        return _exit_code(exc)
    except Arm4dofError as exc:  # a command module that cannot load (its compiled kernels not built)
        print(f"arm4dof: error: {_one_line(exc)}", file=sys.stderr)
        return int(exc.exit_status)
    prefix = f"arm4dof {args.command}"
    try:
        return _dispatch(args)
    except Arm4dofError as exc:
        print(f"{prefix}: error: {_one_line(exc)}", file=sys.stderr)
        return int(exc.exit_status)
    except OSError as exc:
        print(f"{prefix}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt as exc:  # SIGINT, SIGTERM (Interrupted), RecordingInterrupted
        return _interrupted(prefix, exc)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    Args:
        argv: Arguments without the program name; ``None`` reads ``sys.argv[1:]``.

    Returns:
        The exit status (see the module docstring). Only programming errors raise out of
        it, with their traceback.
    """
    try:
        with interrupts_raised():
            return _run(argv)
    except KeyboardInterrupt as exc:  # before a command was chosen, or past its handler
        return _interrupted("arm4dof", exc)
    except WRAPPED_INTERRUPTS as exc:  # in an import of the parser (version_text's MuJoCo)
        interrupt = interrupt_cause(exc)
        if interrupt is None:
            raise
        return _interrupted("arm4dof", interrupt)


def script_main() -> NoReturn:
    """The ``arm4dof`` script and ``python -m arm4dof.experiments``: :func:`main` on ``sys.argv``, then exit
    with its status.

    Before the interpreter exits, :func:`gc.freeze` moves every object left to the collector's permanent
    generation, so the interpreter's shutdown does not traverse them all again (after a campaign the
    process ends about 0.15 s sooner). Nothing is written then: every output is closed before
    :func:`main` returns, and the memory goes back to the OS with the process.
    """
    status = main()
    gc.freeze()
    sys.exit(status)


if __name__ == "__main__":
    script_main()
