"""``arm4dof recover``: rebuild a torn MCAP run log from its intact, CRC-checked chunks."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof recover FILE [--out OUT]``."""
    p = subparsers.add_parser("recover", help="rebuild a torn MCAP file next to the original",
                              description=__doc__)
    p.add_argument("file", type=Path, metavar="FILE", help="the torn .mcap file")
    p.add_argument("--out", type=Path, default=None, help="output file (default FILE's stem + .recovered.mcap)")
    return p


def run(args: argparse.Namespace) -> int:
    """Recover and print how many messages were saved."""
    from arm4dof.envs.logs.mcap_io import recover

    res = recover(args.file, args.out)
    last = "no messages" if res.last_time_s is None else f"up to t = {res.last_time_s:.3f} s"
    print(f"recovered {res.messages} messages ({last}) from {args.file} into {res.out}; "
          f"reading stopped at: {res.stopped_by}")
    return 0
