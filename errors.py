"""The exceptions of arm4dof: one root, :class:`Arm4dofError`, and a typed subclass per kind of fault.

Each class also derives from the built-in exception it refines (``ValueError`` for bad
input, ``RuntimeError`` for a failure at run time), so ``except ValueError`` keeps working.
``exit_status`` is what the ``arm4dof`` command line exits with when it catches one:
2 for a usage error (a bad flag, value, option or spec entry), 1 for a runtime failure
(a missing or corrupt file, a model that cannot be driven, a failed run).

:class:`Interrupted` is not an :class:`Arm4dofError`: it is a ``KeyboardInterrupt`` that
carries the number of the signal that stopped the command (the command line exits with
128 + that number).
"""

from __future__ import annotations

import signal

__all__ = ["Arm4dofError", "KernelBuildError", "UsageError", "ControllerInputError", "SpecError", "ModelFileError", "ModelError",
           "McapFileError", "OutputDirError", "ConfigFileError", "InputFileError", "OutputFileError", "GLBackendError", "SingularJacobianError",
           "CampaignError", "SimulationError", "MissingExtraError", "SolverError", "WorkerError",
           "MovedNameError", "Interrupted", "moved_names"]


class Arm4dofError(Exception):
    """Root of every error arm4dof raises on purpose."""

    exit_status = 1


class UsageError(Arm4dofError, ValueError):
    """A value the caller chose is invalid: wrong shape, NaN or inf, out of range, unknown name."""

    exit_status = 2


class ControllerInputError(UsageError):
    """An input to a controller is malformed: NaN/inf, a wrong shape, or a bad weight or gain."""


class CampaignError(Arm4dofError, RuntimeError):
    """A campaign cannot run or continue: a directory of another spec, a failed chunk, a missing backend."""


class SpecError(UsageError, CampaignError):
    """A campaign spec has a bad key, type or value; the message names it and what is allowed."""

    exit_status = 2


class OutputDirError(UsageError, CampaignError):
    """An output directory that holds runs of another spec, or runs to continue without ``--resume``."""

    exit_status = 2


class ModelFileError(Arm4dofError, ValueError):
    """A model file is missing, unreadable or not valid MJCF; the message names the file."""


class ConfigFileError(UsageError):
    """A task or motor-datasheet file (TOML) is not TOML, or has a bad key, type or value; the
    message names the file and the key."""


class InputFileError(Arm4dofError, OSError):
    """An input file the user named (a task file, a motor datasheet, a campaign spec) is missing, a directory
    or cannot be read; the message names the file and why. A runtime failure (exit 1) like any missing file;
    what the file holds, once read, is checked by :class:`ConfigFileError` or :class:`SpecError` (exit 2)."""


class OutputFileError(Arm4dofError, OSError):
    """An output file cannot be created: its directory is missing, not writable, or not a directory; the
    message names the file and why. A runtime failure (exit 1), the output side of :class:`InputFileError`."""


class ModelError(ControllerInputError):
    """A model the criteria cannot drive: a joint that is not a hinge or slide, no site or no such site,
    an actuator that is not a joint-transmission ``<dcmotor>``, a joint range that cannot be set."""

    exit_status = 1


class McapFileError(Arm4dofError, ValueError):
    """An MCAP file is missing, is not MCAP, or is truncated or corrupt; the message says which."""


class KernelBuildError(Arm4dofError, ImportError):
    """The compiled kernels are missing or were built from other sources (rebuild: ``pip install -e .``)."""


class GLBackendError(Arm4dofError, RuntimeError):
    """No usable OpenGL backend; the message says what was tried and what to install."""


class SingularJacobianError(Arm4dofError, ArithmeticError):
    """The extended Jacobian (eq 18) is singular: det J_EXT ~ 0, eq 19 has no solution."""


class SimulationError(Arm4dofError, RuntimeError):
    """A simulation could not be run to its end (it diverged where the caller asked for no divergence)."""


class MissingExtraError(Arm4dofError, ImportError):
    """A command needs an optional extra that is not installed; the message names the extra and how to get it."""


class SolverError(Arm4dofError, RuntimeError):
    """A numerical solver did not reach a solution (an infeasible problem, say); the message gives its status."""


class WorkerError(Arm4dofError, RuntimeError):
    """A worker process ended before its job was done (killed, out of memory); the message names the job."""


class MovedNameError(Arm4dofError, ImportError):
    """A public name imported from a module it moved out of (a module split); the message names its module now.
    An ``ImportError``, so ``from old import name`` shows that message rather than "cannot import name"."""


def moved_names(module: str, moves: dict[str, str]):
    """A module-level ``__getattr__`` for ``module``: :class:`MovedNameError` for each name of ``moves`` (name ->
    the module it lives in now), ``AttributeError`` for any other name the module lacks."""
    def __getattr__(name: str):
        if name in moves:
            raise MovedNameError(f"{name} moved from {module} to {moves[name]}: import it from there")
        raise AttributeError(f"module {module!r} has no attribute {name!r}")
    return __getattr__


class Interrupted(KeyboardInterrupt):
    """A signal asked the process to stop; ``signum`` is its number (SIGINT 2, SIGTERM 15)."""

    def __init__(self, signum: int) -> None:
        try:
            name = signal.Signals(signum).name
        except ValueError:
            name = f"signal {signum}"
        super().__init__(f"interrupted by {name}")
        self.signum = int(signum)

    def __reduce__(self):  # rebuilt from its signal, so that it crosses a process pool intact
        return type(self), (self.signum,)
