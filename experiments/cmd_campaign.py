"""``arm4dof campaign SPEC.toml``: sweep the reach over a TOML spec on the batched path, locally or on Ray.

Every run becomes one row of a Parquet dataset in ``--out`` (one file per finished
chunk); ``--resume`` continues a killed campaign; at the end ``summary.md`` and
plots are written. The spec format is in the README's "Campaigns" section. With
``--json`` stdout carries the fields of ``CampaignResult`` as one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from arm4dof.errors import CampaignError
from arm4dof.experiments import report
from arm4dof.experiments.argtypes import add_json_flag, non_negative_int, positive_float, output_path
from arm4dof.experiments.campaign.backends import BACKENDS
from arm4dof.experiments.campaign.ray_connect import RAY_TIMEOUT_S
from arm4dof.experiments.campaign.spec import load_spec

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof campaign SPEC [--out DIR] [--backend local|ray] [--workers N] [--threads N]``
    ``[--ray-address ADDR] [--ray-timeout S] [--resume] [--json]``."""
    p = subparsers.add_parser(
        "campaign", help="run a sweep of reaches from a TOML spec",
        description="Sweep the reach over a TOML spec on the batched path, locally or on Ray: one Parquet "
                    "row per run, resumable, with a summary.md and plots at the end.")
    p.add_argument("spec", type=Path, metavar="SPEC.toml", help="campaign spec (see README, Campaigns)")
    p.add_argument("--out", type=output_path, default=None, metavar="DIR",
                   help="output directory (default results/campaigns/<campaign name>)")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local worker processes, or Ray tasks (default local)")
    p.add_argument("--workers", type=non_negative_int, default=None, metavar="N",
                   help="local worker processes, 0 = in this process; CPUs of a local Ray instance "
                        "(default: one per CPU)")
    p.add_argument("--threads", type=non_negative_int, default=None, metavar="N",
                   help="MuJoCo threads per chunk, 0: every CPU (default: CPUs / workers locally, 1 on Ray)")
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="existing Ray cluster (default $RAY_ADDRESS, else start a local instance)")
    p.add_argument("--ray-timeout", type=positive_float, default=RAY_TIMEOUT_S, metavar="S",
                   help=f"give up on a cluster that has not answered after S seconds (default {RAY_TIMEOUT_S:g})")
    p.add_argument("--resume", action="store_true", help="continue the campaign already in --out")
    add_json_flag(p)
    return p


def run(args: argparse.Namespace) -> int:
    """Load the spec, run the campaign, print where the results are and how many runs failed; return 0.

    A run that fails is a row with status ``failed`` (the report lists them); the campaign goes on.

    Raises:
        SpecError: If the spec is not valid TOML or has a bad key, type or value (exit status 2).
        InputFileError: If the spec is missing or cannot be read (exit status 1).
        OutputDirError: If ``--out`` holds another spec's runs, runs without ``--resume``, or is in
            use by another live campaign (exit status 2).
        CampaignError: If a chunk's worker fails, the Ray cluster does not answer within ``--ray-timeout``, or
            every run failed (exit status 1; the report is written first).
    """
    from arm4dof.experiments.campaign.driver import run_campaign  # pyarrow, tqdm: only when a campaign runs

    spec = load_spec(args.spec)
    out = args.out if args.out is not None else Path("results") / "campaigns" / spec.name
    result = run_campaign(spec, out_dir=out, backend=args.backend, workers=args.workers,
                          nthread=args.threads, resume=args.resume, ray_address=args.ray_address,
                          ray_timeout_s=args.ray_timeout,
                          spec_text=spec.text)
    print(f"{result.total} runs ({result.new} new, {result.resumed} resumed, {result.failed} failed) in "
          f"{result.out_dir}; report: {', '.join(p.name for p in result.report_files)}",
          file=sys.stderr if args.json else sys.stdout)
    if args.json:
        report.print_json(dataclasses.asdict(result), getattr(args, "json_out", None))
    if result.total and result.failed == result.total:
        raise CampaignError(f"every one of the {result.total} runs failed; {result.out_dir / 'summary.md'} "
                            "lists their errors")
    return 0
