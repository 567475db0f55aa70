"""``arm4dof inspect``: channels, schemas, message counts, duration, metadata and key metrics of a run log."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from arm4dof.envs.logs.provenance import END_RECORD
from arm4dof.errors import McapFileError
from arm4dof.experiments import report
from arm4dof.experiments.argtypes import add_json_flag

__all__ = ["add_parser", "run", "format_info"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof inspect FILE.mcap [--json]``."""
    p = subparsers.add_parser(
        "inspect", help="summarise an MCAP run log",
        description="Summarise an MCAP run log: channels, schemas, message counts, duration, metadata "
                    "and key metrics recomputed from the logged messages.")
    p.add_argument("file", type=Path, metavar="FILE.mcap", help="the run log to read")
    add_json_flag(p)
    return p


def _value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return " ".join(_value(x) for x in v)
    return str(v)


def format_info(info: dict[str, Any]) -> str:
    """The inspection as text: channels table, duration, metadata, metrics (a log with no messages
    says so instead of showing a zero duration and no metrics)."""
    if not info["messages"]:
        lines = [f"file: {info['file']}", "channels: none", "messages: 0: the log holds no samples (the run "
                 "that wrote it ended, or failed, before its first step was logged)"]
    else:
        rows = [(t, c["schema"], c["encoding"], str(info["counts"][t])) for t, c in sorted(info["channels"].items())]
        lines = [f"file: {info['file']}", "channels:",
                 report.format_table(["topic", "schema", "encoding", "messages"], rows),
                 f"messages: {info['messages']}", f"duration [s]: {info['duration_s']:.6f} "
                 f"(log time {info['start_s']:.6f} .. {info['start_s'] + info['duration_s']:.6f} s, simulation time)"]
    end = info["metadata"].get(END_RECORD)
    if end is not None and end.get("outcome") != "closed":
        lines.append(_ending(end, info["metadata"].get("arm4dof", {})))
    for name, meta in info["metadata"].items():
        if name == END_RECORD:
            continue
        lines.append(f"metadata {name!r}:")
        lines += [f"  {k}: {v if len(v) < 200 else v[:197] + '...'}" for k, v in meta.items()]
    if info["messages"]:
        lines.append("metrics (from the logged messages):")
        lines += [f"  {k}: {_value(v)}" for k, v in info["metrics"].items()] or \
            ["  none: samples are missing or incomplete (a recovered log with a gap?)"]
    return "\n".join(lines)


def _ending(end: dict[str, str], meta: dict[str, str]) -> str:
    """One line for a log whose run did not end normally: how, and how much of the run it covers."""
    last = f" after t = {float(end['last_sample_s']):.3f} s" if end.get("last_sample_s") else " before any sample"
    planned = f" of the run's duration_s = {meta['duration_s']} s" if "duration_s" in meta else ""
    how = end.get("reason") if end.get("outcome") == "interrupted" else f"{end.get('outcome')}: {end.get('reason')}"
    return f"ended early ({how}){last}; the metrics below cover only that part{planned}"


def run(args: argparse.Namespace) -> int:
    """Read every message of the file and print what it holds (text, or one JSON object); return 0.

    Raises:
        McapFileError: If the file is missing, not MCAP, truncated or corrupt (exit status 1).
    """
    from arm4dof.envs.logs.log_summary import run_info
    from arm4dof.envs.logs.mcap_io import damage_report

    damage = damage_report(args.file)  # what recover would find, said before anything is read
    if damage:
        raise McapFileError(damage)
    info = run_info(args.file)
    if args.json:
        report.print_json(info, getattr(args, "json_out", None))
    else:
        print(format_info(info))
    return 0
