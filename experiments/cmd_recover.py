"""``arm4dof recover``: rebuild a torn or damaged MCAP run log from its intact, CRC-checked chunks."""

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
        "recover", help="rebuild a torn or damaged MCAP file next to the original",
        description="Rebuild a torn or damaged MCAP run log from its intact, CRC-checked chunks into a new "
                    "file, skipping damaged chunks, and print the messages and time ranges lost.")
    p.add_argument("file", type=Path, metavar="FILE", help="the torn or damaged .mcap file")
    p.add_argument("--out", type=Path, default=None, metavar="OUT",
                   help="output file (default: FILE's stem + .recovered.mcap)")
    add_json_flag(p)
    return p


def run(args: argparse.Namespace) -> int:
    """Recover the file and say what was saved and what was lost; return 0.

    Damaged chunks never make it fail: they are skipped and listed. With ``--json`` stdout
    carries the fields of ``RecoverResult`` (out, messages, first_time_s, last_time_s,
    stopped_by, counts, lost_messages, damage) as one JSON object and the sentences go to stderr.

    Raises:
        McapFileError: If the file is missing or is not MCAP (exit status 1).
        UsageError: If ``--out`` is the original file: same path, hard link or symlink (exit status 2).
    """
    from arm4dof.envs.logs.recover_file import lost_text, recover

    res = recover(args.file, args.out)
    saved = "no messages" if res.last_time_s is None else f"t = {res.first_time_s:.3f} .. {res.last_time_s:.3f} s"
    text = sys.stderr if args.json else sys.stdout
    print(f"recovered {res.messages} messages ({saved}) from {args.file} into {res.out}; "
          f"reading stopped at: {res.stopped_by}", file=text)
    print(lost_text(res), file=text)
    if args.json:
        report.print_json(dataclasses.asdict(res), getattr(args, "json_out", None))
    return 0
