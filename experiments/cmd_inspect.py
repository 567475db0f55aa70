"""``arm4dof inspect``: channels, schemas, message counts, duration, metadata and key metrics of a run log."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from arm4dof.experiments import report

__all__ = ["add_parser", "run", "format_info"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof inspect FILE.mcap [--json]``."""
    p = subparsers.add_parser("inspect", help="summarise an MCAP run log", description=__doc__)
    p.add_argument("file", type=Path, metavar="FILE.mcap")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    return p


def _value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return " ".join(_value(x) for x in v)
    return str(v)


def format_info(info: dict[str, Any]) -> str:
    """The inspection as text: channels table, duration, metadata, metrics."""
    rows = [(t, c["schema"], c["encoding"], str(info["counts"][t])) for t, c in sorted(info["channels"].items())]
    lines = [f"file: {info['file']}", "channels:",
             report.format_table(["topic", "schema", "encoding", "messages"], rows),
             f"messages: {info['messages']}", f"duration [s]: {info['duration_s']:.6f} "
             f"(log time {info['start_s']:.6f} .. {info['start_s'] + info['duration_s']:.6f} s, simulation time)"]
    for name, meta in info["metadata"].items():
        lines.append(f"metadata {name!r}:")
        lines += [f"  {k}: {v if len(v) < 200 else v[:197] + '...'}" for k, v in meta.items()]
    lines.append("metrics (from the logged messages):")
    lines += [f"  {k}: {_value(v)}" for k, v in info["metrics"].items()]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Read every message of the file and print what it holds."""
    from arm4dof.envs.logs.mcap_io import run_info

    info = run_info(args.file)
    print(json.dumps(report.jsonable(info)) if args.json else format_info(info))
    return 0
