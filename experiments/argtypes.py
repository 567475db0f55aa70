"""argparse value types and flags shared by the subcommands.

Each type turns a bad value into ``argparse.ArgumentTypeError``, which argparse reports as
one line naming the option and exits with status 2 (a usage error).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from arm4dof.errors import UsageError

__all__ = ["positive_float", "non_negative_float", "positive_int", "non_negative_int", "seed", "frame_size",
           "output_path", "add_json_flag", "one_start_rule"]

#: The largest seed: NumPy's legacy ``np.random.seed`` (which Stable-Baselines3 calls) takes 0 .. 2**32 - 1.
SEED_MAX = 2**32 - 1


def _number(text: str, kind: type) -> float | int:
    try:
        return kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = _number(text, float)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be finite and > 0, got {text!r}")
    return value


def non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    value = _number(text, float)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be finite and >= 0, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    value = _number(text, int)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    value = _number(text, int)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def seed(text: str) -> int:
    """argparse type: an integer seed in 0 .. 2**32 - 1 (:data:`SEED_MAX`)."""
    value = _number(text, int)
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be in 0 .. 2**32 - 1 = {SEED_MAX}, got {value}")
    return value


def frame_size(text: str) -> tuple[int, int]:
    """argparse type: WxH in pixels, both in 2..4096."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WxH, e.g. 320x240, got {text!r}") from None
    if not (2 <= w <= 4096 and 2 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"size must be within 2..4096 px, got {text}")
    return w, h


def one_start_rule(start: str | None, start_rule: str | None) -> str | None:
    """The start rule of ``--start RULE`` and ``--start-rule RULE``: the one given, or both when they agree
    (None: neither given).

    Raises:
        UsageError: When both are given and disagree (argparse would silently keep the last).
    """
    if start is not None and start_rule is not None and start != start_rule:
        raise UsageError(f"--start {start} and --start-rule {start_rule} disagree: give one")
    return start if start is not None else start_rule


def output_path(text: str) -> Path:
    """argparse type of ``--out``: a non-empty path (``""`` would silently be the current directory)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must be a path, got an empty one ({text!r})")
    return Path(text)


def add_json_flag(parser: argparse.ArgumentParser) -> None:
    """Add ``--json``: stdout then carries exactly one JSON object and every other line goes to stderr."""
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object on stdout; tables, progress and notes go to stderr")
