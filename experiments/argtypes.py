"""argparse value types shared by the subcommands: each turns a bad value into a usage error naming it."""

from __future__ import annotations

import argparse
import math

__all__ = ["positive_float", "non_negative_float", "frame_size"]


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0, else a usage error naming the value."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be finite and > 0, got {text!r}")
    return value


def non_negative_float(text: str) -> float:
    """argparse type: a finite float >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be finite and >= 0, got {text}")
    return value


def frame_size(text: str) -> tuple[int, int]:
    """argparse type: ``WxH`` in pixels, both in 2..4096."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WxH, e.g. 320x240, got {text!r}") from None
    if not (2 <= w <= 4096 and 2 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"size must be within 2..4096 px, got {text}")
    return w, h
