"""``arm4dof arm7``: every criterion on the Franka Emika Panda near its joint limits (:mod:`.arm7_study`).

Prints the tables and their sentences; with ``--json`` stdout carries one JSON object, the study's
summary. ``--out DIR`` also writes arm7_study.json, arm7_study.md and arm7_<reach>.png there, atomically.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from arm4dof import controllers
from arm4dof.errors import UsageError
from arm4dof.experiments import report
from arm4dof.experiments.argtypes import add_json_flag, positive_float, output_path

__all__ = ["add_parser", "run"]

DESCRIPTION = ("Run every criterion on the Franka Emika Panda (assets/panda.xml, 7 limited joints) along two "
               "reaches (the default reach of a foreign model, and one that folds the elbow towards its limit) "
               "with and without the joint-limit barrier and clamp, and print the tip error, the least margin "
               "to the joint limits, clamps, saturation and peak speeds.")
#: Longest --horizon-s [s]: the reach lasts 1 s, and a run holds its trace in memory.
MAX_HORIZON_S = 10.0


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof arm7 [--out DIR] [--json] [--horizon-s S] [--controllers A,B] [--reaches A,B]``
    ``[--limit-gain-scale K]``."""
    from arm4dof.experiments.arm7_study import REACHES
    from arm4dof.experiments.paper import PAPER_CONTROLLERS

    p = subparsers.add_parser("arm7", help="the criteria on the Franka Emika Panda (7 joints, limited)",
                              description=DESCRIPTION)
    add_json_flag(p)
    p.add_argument("--out", type=output_path, default=None, metavar="DIR",
                   help="also write arm7_study.json, arm7_study.md and arm7_<reach>.png here")
    p.add_argument("--horizon-s", type=positive_float, default=None, metavar="S",
                   help=f"simulate S s of the 1 s reach (at most {MAX_HORIZON_S:g}; default 1)")
    p.add_argument("--controllers", default=",".join(PAPER_CONTROLLERS), metavar="A,B",
                   help="comma-separated criteria (default: all six)")
    p.add_argument("--limit-gain-scale", type=positive_float, default=1.0, metavar="K",
                   help="the barrier's limit_gain as K times each criterion's default (default 1)")
    p.add_argument("--reaches", default=",".join(REACHES), metavar="A,B",
                   help=f"comma-separated reaches of {sorted(REACHES)} (default: both)")
    return p


def run(args: argparse.Namespace) -> int:
    """Run the study and print it (the table, or one JSON object); write ``--out``'s files; return 0.

    Raises:
        UsageError: On an unknown criterion or reach, an empty list of either, a horizon past :data:`MAX_HORIZON_S`,
            or an ``--out`` that is a file or lies inside one (exit status 2).
        OSError: If ``--out`` cannot be written (exit status 1), found before anything is simulated.
        OutputDirBusy: If another arm4dof process (a study, a paper run, a campaign) holds ``--out`` (exit 2).
    """
    from arm4dof.experiments.progress_bar import Bar

    from arm4dof.envs.logs.outputs import check_output_dir, check_writable
    from arm4dof.experiments import arm7_report
    from arm4dof.experiments.arm7_study import REACHES, VARIANTS, run_study, study_summary
    from arm4dof.experiments.campaign.outdir import OutputLock

    names = _names("--controllers", args.controllers, controllers.CONTROLLERS)
    reaches = _names("--reaches", args.reaches, REACHES)
    if args.horizon_s is not None and args.horizon_s > MAX_HORIZON_S:
        raise UsageError(f"--horizon-s must be at most {MAX_HORIZON_S:g} s, got {args.horizon_s:g}")
    if args.out is not None:
        check_output_dir(args.out)  # as paper's and campaign's: a file there exits 2, /proc/x 1, in words
        args.out.mkdir(parents=True, exist_ok=True)
        check_writable(args.out / arm7_report.JSON_NAME, "the study's summary")
    total = len(names) * len(reaches) * len(VARIANTS)
    # A second study on the same --out is refused (as paper's), not left to mix its files with this one's.
    with OutputLock(args.out) if args.out is not None else contextlib.nullcontext():
        with Bar(total=total, desc="arm4dof arm7", unit="run", file=sys.stderr, disable=None) as bar:
            runs = run_study(names, reaches, horizon_s=args.horizon_s, gain_scale=args.limit_gain_scale,
                             progress=lambda done: (bar.set_postfix_str(done), bar.update()))
        summary = study_summary(runs, gain_scale=args.limit_gain_scale)
        if args.out is not None:
            arm7_report.write_outputs(args.out, runs, summary)
    if args.json:
        report.print_json(summary, getattr(args, "json_out", None))
    else:
        print(arm7_report.markdown(summary))
    return 0


def _names(flag: str, text: str, known) -> list[str]:
    """The names of a comma-separated ``flag``, in order, each once, all of ``known``."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise UsageError(f"{flag} {text!r} names nothing: give one or more of {', '.join(sorted(known))}, comma-separated")
    unknown = sorted(set(names) - set(known))
    if unknown:
        raise UsageError(f"{flag}: unknown {', '.join(unknown)}; choose from {', '.join(sorted(known))}")
    return list(dict.fromkeys(names))
