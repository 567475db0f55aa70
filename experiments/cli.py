"""The ``arm4dof`` command line: one module per subcommand, registered by name.

Each subcommand is a module ``arm4dof.experiments.cmd_<name>`` with two functions::

    add_parser(subparsers) -> argparse.ArgumentParser   # declare its options
    run(args) -> int                                      # do the work, return the exit code

Adding a subcommand is one entry in :data:`COMMANDS`. Errors the user can fix
(a missing or malformed model file, a model the controllers cannot drive, an
unreadable output path) print one line to stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from arm4dof.assets import ModelFileError
from arm4dof.controllers.errors import ControllerInputError
from arm4dof.controllers.jit import interrupt_cause
from arm4dof.envs.render.gl_check import GLBackendError
from arm4dof.envs.logs.mcap_io import McapFileError
from arm4dof.experiments.campaign.spec_values import CampaignError

__all__ = ["COMMANDS", "EXIT_USAGE", "USER_ERRORS", "build_parser", "main"]

#: Subcommands, in help order; ``"x"`` is the module ``arm4dof.experiments.cmd_x``.
COMMANDS: list[str] = ["model", "run", "paper", "campaign", "video", "inspect", "recover"]

#: Exit status for errors in the user's input (argparse uses the same).
EXIT_USAGE = 2

#: Exceptions reported as one line and exit status 2 instead of a traceback.
USER_ERRORS: tuple[type[BaseException], ...] = (ModelFileError, ControllerInputError, CampaignError, OSError,
                                                 McapFileError, GLBackendError)


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="arm4dof",
        description="Human-like optimal control of a redundant 4-DOF arm (Lazarevic 2005) "
        "on MuJoCo with DC motors.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"arm4dof.experiments.cmd_{name}")
        module.add_parser(sub).set_defaults(run=module.run)
    return parser


def _one_line(exc: BaseException) -> str:
    """The exception's message with every run of whitespace (newlines too) made one space."""
    return " ".join(str(exc).split()) or type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    Args:
        argv: Arguments without the program name; ``None`` reads ``sys.argv[1:]``.

    Returns:
        The exit status: 0 on success, 2 on a usage or input error.
    """
    parser = build_parser()
    args = parser.parse_args(None if argv is None else list(argv))
    try:
        return int(args.run(args))
    except USER_ERRORS as exc:
        print(f"arm4dof {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except SystemError as exc:  # Ctrl-C that landed inside a kernel call: surface it as itself
        interrupt = interrupt_cause(exc)
        if interrupt is None:
            raise
        raise interrupt from None


if __name__ == "__main__":
    sys.exit(main())
