"""``arm4dof optimal``: the whole-reach optimum of each cost beside the local criterion's run.

Writes ``optimal.json`` (per cost: local and global cost, their ratio, the playback's tip error, q(T),
the energy balance, IPOPT's record; and every option that shaped them) and ``optimal_joints.png`` into
``--out``; with ``--mcap`` one MCAP log per playback, with ``--video`` ``optimal.mp4``. When ``--out``
holds a paper run's ``summary.json``, its ``comparison.md`` is rendered again with the new section, which
names every option (S, T, the horizon, the start rule, the reach) in which the paper run differs from these.
Needs the optional extra ``optimal`` (CasADi with IPOPT).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


from arm4dof.envs.logs.outputs import write_atomic
from arm4dof.experiments import report
from arm4dof.envs.core.trajectory import PAPER_BUMP_M, PAPER_END_M, PAPER_START_M, HumanLikeReach
from arm4dof.experiments.argtypes import add_json_flag, non_negative_float, positive_float, positive_int, output_path
from arm4dof.experiments.optimal import CRITERIA
from arm4dof.experiments.optimal.report import OPTIMAL_JSON, solver_warnings
from arm4dof.experiments.progress_bar import Bar

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof optimal [--json] [--out DIR] [--criteria ...] [--intervals N] [--duration-s T]
    [--start-m X Y Z] [--end-m X Y Z] [--bump-m X Y Z] [--mcap [--image-hz HZ]] [--video]``."""
    p = subparsers.add_parser(
        "optimal", help="the whole-reach optimum of each cost beside the local criteria (needs [optimal])",
        description="Minimise each cost over the whole reach (CasADi + IPOPT, direct transcription) subject to the "
                    "tip on eq 90 and the motor limits, play each optimum back in MuJoCo through the motors, and "
                    "write optimal.json, optimal_joints.png and, where DIR holds a paper run, comparison.md.")
    p.add_argument("--out", type=output_path, default=Path("results/paper"), metavar="DIR",
                   help="output directory (default results/paper, beside arm4dof paper's files)")
    p.add_argument("--criteria", nargs="+", choices=list(CRITERIA), default=list(CRITERIA), metavar="NAME",
                   help=f"costs to optimise (default all: {' '.join(CRITERIA)})")
    p.add_argument("--intervals", type=positive_int, default=100, metavar="N",
                   help="intervals of the transcription over T (default 100, 10 ms for the 1 s reach)")
    g = p.add_argument_group("the reach (eq 90; default the paper's)")
    g.add_argument("--duration-s", type=positive_float, default=1.0, metavar="T", help="duration T [s] (default 1)")
    for name, default in (("start", PAPER_START_M), ("end", PAPER_END_M), ("bump", PAPER_BUMP_M)):
        g.add_argument(f"--{name}-m", type=float, nargs=3, default=list(default), metavar=("X", "Y", "Z"),
                       help=f"eq 90's {name} {'vector' if name == 'bump' else 'point'} [m] (default {default})")
    p.add_argument("--end", choices=("free", "rest"), default="free",
                   help="the joints at T: free (default; the tip is at rest, the joints may still move) or rest "
                        "(qd(T) = 0, as the rest-to-rest models of minimum jerk / torque change; qdd(T) stays free)")
    p.add_argument("--mcap", action="store_true", help="log each playback to DIR/optimal_<cost>.mcap")
    p.add_argument("--image-hz", type=non_negative_float, default=10.0, metavar="HZ",
                   help="camera images per simulated second in the MCAP logs, at most 1/h; 0: none (default 10)")
    p.add_argument("--video", action="store_true", help="write DIR/optimal.mp4, the playbacks side by side")
    add_json_flag(p)
    return p


def _is_paper_summary(summary) -> bool:
    """Whether ``summary`` has the shape of ``arm4dof paper``'s summary.json: a ``run`` record and, per
    controller, a metrics record with its ``start_rule``."""
    controllers = summary.get("controllers") if isinstance(summary, dict) else None
    return (isinstance(controllers, dict) and bool(controllers) and isinstance(summary.get("run"), dict)
            and all(isinstance(m, dict) and "start_rule" in m for m in controllers.values()))


def _rerender_comparison(out: Path) -> bool:
    """comparison.md again from DIR's summary.json (which now finds optimal.json); False without a summary
    or with one that is not a paper run's (then a note on stderr says so). Where the paper run's options
    differ from this run's, a note on stderr names them, as the section does."""
    from arm4dof.experiments.optimal.report import paper_differences, read_optimal
    from arm4dof.experiments.paper_outputs import write_comparison

    try:
        summary = json.loads((out / "summary.json").read_text())
    except OSError:
        return False
    except ValueError:
        summary = None
    if not _is_paper_summary(summary):
        print(f"arm4dof optimal: {out / 'summary.json'} is not a paper run's summary; comparison.md not rendered",
              file=sys.stderr)
        return False
    write_comparison(out, summary)
    optimal = read_optimal(out)
    differ = paper_differences(summary, optimal["options"]) if optimal else []
    if differ:
        print(f"arm4dof optimal: note: not like for like with the paper run in {out}: {'; '.join(differ)} "
              "(comparison.md's section says so)", file=sys.stderr)
    return True


def _check(args: argparse.Namespace) -> HumanLikeReach:
    """What can fail before any run: CasADi missing (the error names the extra), a reach that is not
    finite, an ``--image-hz`` above 1/h with ``--mcap``,
    :func:`~arm4dof.experiments.optimal.problem.check_problem` (N, T, the reach) and a T that is not a whole number
    of the model's steps; the reach."""
    from arm4dof.assets import load_model
    from arm4dof.controllers import Robot
    from arm4dof.envs.logs.camera_images import check_image_rate
    from arm4dof.experiments.optimal import require_casadi
    from arm4dof.experiments.optimal.problem import check_problem
    from arm4dof.experiments.reach import check_whole_steps

    require_casadi()
    reach = HumanLikeReach(start_m=args.start_m, end_m=args.end_m, bump_m=args.bump_m, duration_s=args.duration_s)
    robot = Robot(load_model())
    if args.mcap:
        check_image_rate(args.image_hz, float(robot.model.opt.timestep))
    check_problem(robot, reach, args.intervals)
    # the playbacks and local runs end at T only on a whole step: said here, with the flag, before any solve
    check_whole_steps(float(robot.model.opt.timestep), args.duration_s, span_name="--duration-s", fixed_step=True)
    return reach


def _payload(comparisons, options: dict, wall_s: float) -> dict:
    """optimal.json: the criteria's entries, every option, the provenance of the runs and the wall time [s]."""
    first = comparisons[0].playback.provenance
    return {"criteria": {c.criterion: c.entry() for c in comparisons}, "options": options,
            "provenance": {k: first[k] for k in ("package_version", "git_commit", "mujoco_version", "model_sha256",
                                                 "motors", "timestep_s", "integrator")},
            "wall_s": wall_s}


def run(args: argparse.Namespace) -> int:
    """Solve, play back and write every output; print the table (stderr with ``--json``); return 0.

    Raises:
        MissingExtraError: Without CasADi (exit 1). UsageError: A bad N, an ``--out`` that is a file or inside one
            (exit 2); OSError: an ``--out`` that cannot be written (exit 1).
        SolverError: IPOPT did not solve a problem, with its status (exit 1).
        OutputDirBusy: Another campaign or optimal run holds DIR (exit 2).
    """
    from arm4dof.envs.logs.outputs import check_output_dir
    from arm4dof.experiments.campaign.outdir import OutputLock

    out: Path = args.out
    check_output_dir(out)  # as paper's: a file there exits 2 in words, before CasADi is imported
    reach = _check(args)
    out.mkdir(parents=True, exist_ok=True)
    with OutputLock(out):  # two runs into one DIR: the second refused
        return _run_locked(args, reach, out)


def _run_locked(args: argparse.Namespace, reach: HumanLikeReach, out: Path) -> int:
    """:func:`run` with ``out`` locked."""
    from arm4dof.experiments.optimal.compare import PATH_TOLERANCE_M, compare_criteria
    from arm4dof.experiments.optimal.report import optimal_section, write_figure

    began = time.perf_counter()
    with Bar(total=len(args.criteria), desc="arm4dof optimal", unit="cost", file=sys.stderr, disable=None) as bar:
        def progress(name: str) -> None:
            bar.set_postfix_str(name)
            bar.update()

        comparisons, options = compare_criteria(
            args.criteria, intervals=args.intervals, reach=reach, end=args.end, mcap_dir=out if args.mcap else None,
            record_options={"image_rate_hz": args.image_hz}, progress=progress)
    data = _payload(comparisons, options, time.perf_counter() - began)
    write_atomic(out / OPTIMAL_JSON, json.dumps(report.jsonable(data), indent=2) + "\n")
    write_figure(out, comparisons)
    if args.video:
        _video(out, comparisons)
    rerendered = _rerender_comparison(out)
    for c in comparisons:
        if not c.entry()["path_error_m"]["within_tolerance"]:
            print(f"arm4dof optimal: WARNING: the {c.criterion} optimum strays {c.dense_path_error_max_m:.3g} m from "
                  f"eq 90 between the knots (tolerance {PATH_TOLERANCE_M:g} m); raise --intervals", file=sys.stderr)
    for line in solver_warnings(report.jsonable(data)):
        print(f"arm4dof optimal: {line}", file=sys.stderr)
    text = sys.stderr if args.json else sys.stdout
    print("\n".join(optimal_section(report.jsonable(data))[4:-1]), file=text)
    print(f"wrote {out}/{OPTIMAL_JSON}, optimal_joints.png" + (", comparison.md" if rerendered else "")
          + f" in {data['wall_s']:.1f} s", file=text)
    if args.json:
        report.print_json({**data, "out_dir": out}, getattr(args, "json_out", None))
    return 0


def _video(out: Path, comparisons) -> None:
    """optimal.mp4: every playback side by side, at a quarter of real time, like paper.mp4; without OpenGL
    a note on stderr (every other output is written already)."""
    from arm4dof.envs.render.grid import write_grid_video
    from arm4dof.errors import GLBackendError
    from arm4dof.experiments.palette import rgba

    try:
        write_grid_video([c.playback.trace for c in comparisons], out / "optimal.mp4", columns=3, fps=24.0,
                         speed=0.25, clock=True, labels=[f"optimal {c.criterion}" for c in comparisons],
                         trace_rgbas=[rgba(c.criterion) for c in comparisons], shadows=False)
    except GLBackendError as exc:
        print(f"arm4dof optimal: optimal.mp4 not written: {' '.join(str(exc).split())} (every other output is "
              "complete)", file=sys.stderr)
