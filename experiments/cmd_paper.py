"""``arm4dof paper``: the paper's section 4 example under every criterion, with all its outputs.

Writes summary.json, joints.csv, fig6_joints.png, tip_path.png, comparison.md,
one MCAP log per controller and, unless ``--no-video``, paper.mp4 with the
controllers side by side (the only output that needs OpenGL). With ``--json`` stdout
carries one JSON object: the summary (as in summary.json) plus ``out_dir``, ``files`` (the
names of the files this run wrote) and ``phase_end_s`` (when each phase ended, seconds after
the start; the phases overlap in the worker processes, so these are not durations); the
per-controller lines go to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any


from arm4dof.controllers.weights import WEIGHT_NAMES
from arm4dof.envs.core.start import START_RULES
from arm4dof.envs.logs.outputs import check_outputs, stale_partials
from arm4dof.errors import GLBackendError
from arm4dof.experiments import paper_outputs as outputs
from arm4dof.experiments import report
from arm4dof.experiments.argtypes import (add_json_flag, non_negative_float, one_start_rule, output_path, positive_float,
                                         positive_int)
from arm4dof.experiments.campaign.outdir import OutputLock
from arm4dof.experiments.energy_section import losses_j
from arm4dof.experiments.paper import PAPER_CONTROLLERS, check_run, other_weights, paper_check, submit_paper
from arm4dof.experiments.paper_pool import MAX_WORKERS, PaperPool
from arm4dof.experiments.progress_bar import Bar

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof paper [--out DIR] [--weights model|paper] [--no-video] [--horizon-s S] [--image-hz HZ]
    [--workers N] [--json]``."""
    p = subparsers.add_parser(
        "paper", help="reproduce the paper's example with every criterion",
        description="Run the paper's section 4 example under every criterion and write summary.json, "
                    "joints.csv, the figures, comparison.md, one MCAP log per controller and paper.mp4.")
    p.add_argument("--out", type=output_path, default=Path("results/paper"), metavar="DIR",
                   help="output directory (default: results/paper)")
    p.add_argument("--weights", choices=WEIGHT_NAMES, default="model",
                   help="S of eq 96: the model's diag M(q0) (default) or the paper's printed one")
    p.add_argument("--no-video", action="store_true", help="skip paper.mp4")
    p.add_argument("--horizon-s", type=positive_float, default=1.0, metavar="S",
                   help="simulated time [s] (default 1 = the whole reach; shorter truncates it)")
    p.add_argument("--image-hz", type=non_negative_float, default=10.0, metavar="HZ",
                   help="camera images per simulated second in the MCAP logs, at most 1/h; 0: none (default 10)")
    p.add_argument("--start", choices=sorted(START_RULES), default=None,
                   help="consistent (default): each criterion from its own qd(0) on eq 90; rest: every criterion "
                        "from qd(0) = 0 on eq 90 blended to rest at t = 0")
    p.add_argument("--start-rule", choices=sorted(START_RULES), default=None,
                   help="the same as --start (as arm4dof run's); both given must agree")
    study = p.add_mutually_exclusive_group()
    study.add_argument("--feedback-study", action="store_true",
                       help="run every criterion, not only velocity, with feedback on and off at h = 2, 1, 0.5 and "
                            "0.25 ms for comparison.md's open-loop tables (48 runs instead of 8; a minute or more)")
    study.add_argument("--no-feedback-study", action="store_true",
                       help="leave the open-loop tables out of comparison.md (8 runs, a few seconds, fewer)")
    p.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help=f"worker processes for the runs, figures and video frames, 1-{MAX_WORKERS} (default: one "
                        "per CPU this process may use, whatever the load)")
    add_json_flag(p)
    return p


def _images_without_gl(args: argparse.Namespace) -> str:
    """With camera images asked for (``--image-hz`` > 0) where no OpenGL library of the backends MuJoCo would try
    loads (a bare machine): set ``args.image_hz`` to 0 and ``args.no_video``, and return the note saying so; else
    ``""``. Only the libraries are tried (no GL context is made here: the workers are forked after this)."""
    from arm4dof.envs.render.gl_check import backend_order, install_hint, library_loads

    order = backend_order()
    if args.image_hz == 0 or any(library_loads(b) for b in order):
        return ""
    args.image_hz, args.no_video = 0.0, True
    return (f"arm4dof paper: no OpenGL library loads ({', '.join(order)}): the MCAP logs carry no camera images "
            f"(as with --image-hz 0) and paper.mp4 is not written; {install_hint(order)}")


def _video(out: Path, runs, *, jobs, bar: Bar) -> str:
    """Write paper.mp4 from ``jobs`` (:func:`~arm4dof.experiments.paper_outputs.start_video`, None if
    skipped); without OpenGL, say so and keep every other output."""
    if jobs is None:
        return ""
    bar.set_postfix_str("paper.mp4")
    try:
        outputs.write_video(out, runs, jobs=jobs)
    except GLBackendError as exc:
        (out / "paper.mp4").unlink(missing_ok=True)  # an earlier run's: not of this run
        return (f"arm4dof paper: paper.mp4 not written: {' '.join(str(exc).split())} "
                "(every other output is complete; --no-video skips the video)")
    return ""


def _study(args: argparse.Namespace, bar: Bar, pool: PaperPool) -> dict | None:
    """The open/closed-loop study's rows, its elapsed time ``wall_s`` and its runs' wall times summed
    ``runs_wall_s_sum`` [s]: the velocity criterion (the paper's example) by default, every criterion with
    ``--feedback-study``, none with ``--no-feedback-study``."""
    if args.no_feedback_study:
        return None
    from arm4dof.experiments import feedback_study

    names = PAPER_CONTROLLERS if args.feedback_study else ("velocity",)
    rows, wall = feedback_study.timed_study(controllers=names, start=args.start, weights=args.weights,
                                            progress=bar.set_postfix_str, pool=pool)
    return {"rows": rows, "wall_s": wall, "runs_wall_s_sum": feedback_study.runs_wall_s_sum(rows)}


def _stamps(out: Path) -> dict[str, int]:
    """Modification time [ns] of each file directly in ``out``, by name."""
    return {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.is_file()}


def _written(out: Path, before: dict[str, int]) -> list[str]:
    """The names of the files in ``out`` written since ``before`` (:func:`_stamps`), sorted."""
    return sorted(name for name, t in _stamps(out).items() if before.get(name) != t)


def _print_results(args: argparse.Namespace, out: Path, summary: dict[str, Any], *, seconds: float,
                   written: list[str]) -> None:
    """The per-controller lines (stdout, or stderr with ``--json``), then the JSON object if asked for."""
    text = sys.stderr if args.json else sys.stdout
    print(f"wrote {out}/ in {seconds:.1f} s", file=text)
    for name, m in summary["controllers"].items():
        sat = m["saturated_steps"]
        print(f"  {name:<18} max tip error {m['max_tip_error_m'] * 1e3:8.4f} mm   losses "
              f"{losses_j(m):7.3f} J   electrical energy {m['electrical_energy_j']:8.3f} J"
              + (f"   {sat} saturated steps" if sat else ""), file=text)
    if args.json:
        report.print_json({**summary, "out_dir": out, "files": written,
                           "phase_end_s": getattr(args, "phase_end_s", None)}, getattr(args, "json_out", None))


def run(args: argparse.Namespace) -> int:
    """Run the example, write every output and print the per-controller metrics; return 0.

    The runs, the figures and the video's frames are jobs of a :class:`PaperPool` (``--workers``
    processes); this process collects them in order and writes the files. Without OpenGL, paper.mp4
    is skipped with a note on stderr and every other output is written.

    Raises:
        UsageError: When ``--start`` and ``--start-rule`` disagree, ``--image-hz`` is above the physics
            rate or ``--horizon-s`` is not a whole number of steps or longer than a run may last (before
            anything is written or removed).
    """
    from arm4dof.assets import load_model
    from arm4dof.envs.logs.camera_images import check_image_rate  # imported only when the command runs
    from arm4dof.experiments.reach import check_whole_steps

    args.start = one_start_rule(args.start, getattr(args, "start_rule", None)) or "consistent"
    h = load_model().opt.timestep
    check_image_rate(args.image_hz, h)  # as the runs' recorders will, before any removal
    check_whole_steps(h, args.horizon_s, span_name="--horizon-s", fixed_step=True)  # likewise
    no_gl = _images_without_gl(args)
    if no_gl:
        print(no_gl, file=sys.stderr)
    out: Path = args.out
    check_outputs({"--out file": [out / name for name in _outputs(args)]}, directories={"--out": out})
    # Checks --workers before anything is written; starts workers at the first job. Forked: this is a fresh CLI
    # process and nothing has rendered in it yet (the pool is made before any GL context could be).
    pool = PaperPool(args.workers, fork=True)
    shared = None
    try:
        shared = _frames_memory(args, pool)
        # The lock refuses a second paper run on the same --out instead of interleaving it into the logs;
        # it is released after the pool has stopped its workers.
        with OutputLock(out):
            try:
                with pool:
                    return _run_locked(args, out, pool, shared)
            finally:  # the workers are stopped: a figure or video they were saving when stopped left its temporary
                _remove_own_partials(out)
    finally:
        pool.close()
        if shared is not None:
            shared.close()


#: The files ``arm4dof paper`` writes into ``--out`` (besides one MCAP log per controller).
OWN_OUTPUTS = ("summary.json", "joints.csv", "comparison.md", "fig6_joints.png", "tip_path.png", "paper.mp4")


def _outputs(args: argparse.Namespace) -> list[str]:
    """The names of the files this run writes into ``--out``: :data:`OWN_OUTPUTS` (paper.mp4 unless
    ``--no-video``) and one MCAP log per controller."""
    return [*(name for name in OWN_OUTPUTS if name != "paper.mp4" or not args.no_video),
            *(f"{name}.mcap" for name in PAPER_CONTROLLERS)]


def _remove_stale(out: Path, keep: list[str]) -> None:
    """Remove the outputs of an earlier paper run in ``out`` that this run does not write (not in ``keep``),
    so that no file of another run is left beside this run's; and its summary.json, which describes MCAP logs
    this run is about to overwrite (until this run writes its own, ``out`` has none). Only files that the
    earlier run's summary.json lists as its own (``files``) are removed: a file of the same name that no paper
    run wrote, or one beside a summary without that list, is left as it is."""
    earlier = _earlier_files(out / "summary.json")
    for name in OWN_OUTPUTS:
        if name in earlier and (name not in keep or name == "summary.json"):
            (out / name).unlink(missing_ok=True)


def _earlier_files(summary: Path) -> set[str]:
    """The files an earlier paper run's ``summary`` names as its own (with itself), or none when there is no
    such summary (missing, not JSON, or without a ``files`` list)."""
    try:
        files = json.loads(summary.read_text(encoding="utf-8")).get("files")
    except (OSError, ValueError, AttributeError):
        return set()
    return {*files, summary.name} if isinstance(files, list) and all(isinstance(f, str) for f in files) else set()


def _remove_own_partials(out: Path) -> None:
    """Remove the temporaries of this command's own outputs in ``out`` (a writer stopped while it saved one,
    now or in an earlier killed run), and only those: another command writing into ``out`` keeps its own."""
    for stale in stale_partials(out, of=(*OWN_OUTPUTS, *(f"{name}.mcap" for name in PAPER_CONTROLLERS))):
        stale.unlink(missing_ok=True)


def _frames_memory(args: argparse.Namespace, pool: PaperPool):
    """Memory the forked workers inherit for the video's frames (made before the first job forks them);
    None when the workers are spawned, no video is made, or the memory cannot be mapped (the frames then
    come back through the pool's result pipe)."""
    if pool.start_method != "fork" or args.no_video:
        return None
    try:
        return outputs.video_frames_memory()
    except OSError:
        return None


def _run_locked(args: argparse.Namespace, out: Path, pool: PaperPool, shared=None) -> int:
    """:func:`run` once ``out`` is locked."""
    _remove_stale(out, _outputs(args))
    before = _stamps(out)
    start = time.perf_counter()
    phases: dict[str, float] = {}  # when each phase ended [s after the start], for --json and benchmarks

    def done(phase: str) -> None:
        phases[phase] = time.perf_counter() - start

    futures = submit_paper(pool, weights=args.weights, horizon_s=args.horizon_s, mcap_dir=out,
                           image_hz=args.image_hz, start=args.start)  # first: the pool forks before the bar draws
    other = pool.submit(check_run, other_weights(args.weights), args.horizon_s, args.start)
    with Bar(total=len(PAPER_CONTROLLERS) + 2, desc="arm4dof paper", unit="task", file=sys.stderr,
             disable=None) as bar:
        study = _study(args, bar, pool)
        done("feedback_study")
        runs = []
        for name, future in futures.items():
            runs.append(future.result())
            bar.set_postfix_str(name)
            bar.update()
        done("runs_and_mcap")
        figures = outputs.write_figures(out, runs, submit=pool.submit)
        video = None if args.no_video else outputs.start_video(runs, submit=pool.submit, shared=shared)
        check = paper_check(runs, weights=args.weights, start=args.start, other_q_final_rad=other.result())
        # summary.json names a video only once paper.mp4 is closed: null while it is made, and for good when
        # it is not written (no GL, --no-video) or the run is stopped first.
        summary = outputs.write_summary(out, runs, weights=args.weights, check=check, study=study,
                                        files=sorted({*_written(out, before), "summary.json"}))
        outputs.write_joints_csv(out, runs)
        outputs.write_comparison(out, summary)
        done("summary_csv_comparison")
        video_note = _video(out, runs, jobs=video, bar=bar)
        if video is not None and not video_note:
            summary = outputs.summary_with_video(out, summary, outputs.video_settings(video))
        done("video")
        bar.update()
        bar.set_postfix_str("figures")
        for future in figures:
            future.result()
        done("figures")
        bar.update()
    args.phase_end_s = phases
    if video_note:
        print(video_note, file=sys.stderr)
    summary = outputs.summary_with_video(out, summary, summary["video"], files=_written(out, before))
    written = _written(out, before)
    _print_results(args, out, summary, seconds=time.perf_counter() - start, written=written)
    return 0
