"""``arm4dof recover``: rebuild a torn MCAP run log from its intact, CRC-checked chunks."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from arm4dof.experiments import report
from arm4dof.experiments.argtypes import add_json_flag

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof recover FILE [--out OUT] [--json]``."""
    p = subparsers.add_parser(
        "recover", help="rebuild a torn MCAP file next to the original",
        description="Rebuild a torn MCAP run log from its intact, CRC-checked chunks into a new file.")
    p.add_argument("file", type=Path, metavar="FILE", help="the torn .mcap file")
    p.add_argument("--out", type=Path, default=None, metavar="OUT",
                   help="output file (default: FILE's stem + .recovered.mcap)")
    add_json_flag(p)
    return p


def run(args: argparse.Namespace) -> int:
    """Recover the file and say how many messages were saved; return 0.

    With ``--json`` stdout carries the fields of ``RecoverResult`` (out, messages,
    last_time_s, stopped_by, counts) as one JSON object and the sentence goes to stderr.

    Raises:
        McapFileError: If the file is missing or is not MCAP (exit status 1).
        UsageError: If ``--out`` names the original file (exit status 2).
    """
    from arm4dof.envs.logs.mcap_io import recover

    res = recover(args.file, args.out)
    last = "no messages" if res.last_time_s is None else f"up to t = {res.last_time_s:.3f} s"
    print(f"recovered {res.messages} messages ({last}) from {args.file} into {res.out}; "
          f"reading stopped at: {res.stopped_by}", file=sys.stderr if args.json else sys.stdout)
    if args.json:
        report.print_json(dataclasses.asdict(res), getattr(args, "json_out", None))
    return 0
