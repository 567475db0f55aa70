"""``arm4dof run``: a reach (the paper's eqs 90-91 by default) closed loop in MuJoCo at 1 kHz with the DC motors.

``--model PATH --site NAME`` runs any MJCF arm of hinge joints driven by ``<dcmotor>`` actuators
(``--attach-motors DATASHEET.toml`` replaces other actuators), ``--start X,Y,Z --end X,Y,Z
--duration-s T`` or ``--task FILE`` sets the reach, ``--joint-limits human`` gives the paper's
arm human-like ranges. ``--start-rule consistent|rest`` is the start rule; ``--start consistent``
and ``--start rest`` keep working for it (a point has three numbers, a rule is a word: no clash).

Prints a readable summary on stdout; with ``--json`` stdout carries only one JSON object
with the run's metrics and the summary table goes to stderr. OpenGL is used only for
``--video`` and for camera images in ``--mcap`` (``--image-hz 0`` records none).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from arm4dof import controllers
from arm4dof.experiments import report
from arm4dof.experiments.argtypes import add_json_flag, frame_size, non_negative_float, one_start_rule, positive_float
from arm4dof.experiments.energy_section import balance_losses_j
from arm4dof.envs.logs.outputs import check_outputs, check_writable
from arm4dof.envs.logs.recorder_safety import RecordingInterrupted
from arm4dof.experiments.reach import run_reach
from arm4dof.assets.build import JOINT_LIMITS, ModelSource
from arm4dof.controllers.weights import WEIGHT_NAMES
from arm4dof.envs.core import START_RULES
from arm4dof.errors import UsageError
from arm4dof.experiments.task_file import load_task

__all__ = ["add_parser", "run"]

DESCRIPTION = ("Simulate a reach closed loop in MuJoCo at 1 kHz with the DC motors and print its metrics: the "
               "paper's (eqs 90-91) by default, or any model (--model, --site) and reach (--start, --end, "
               "--duration-s or --task). OpenGL is needed only for --video and for camera images in --mcap "
               "(--image-hz 0 records none).")


def point_or_rule(text: str) -> str | tuple[float, float, float]:
    """argparse type of ``--start``: a start rule (a key of START_RULES) or a point X,Y,Z [m]."""
    return text if text in START_RULES else point(text)


def point(text: str) -> tuple[float, float, float]:
    """argparse type: a point X,Y,Z [m] of three finite numbers (write ``--end=-0.1,0.2,0.3`` for a leading minus)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected a point X,Y,Z [m] of three finite numbers "
                                         f"(or, for --start, one of {sorted(START_RULES)}), got {text!r}")
    return values


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof run --controller NAME [--weights model|paper] [--duration-s T] [--json]``
    ``[--mcap FILE [--image-hz HZ] [--image-size WxH]] [--video FILE [--video-fps FPS] [--video-size WxH]]``."""
    p = subparsers.add_parser("run", help="simulate the paper's reach with one controller",
                              description=DESCRIPTION)
    p.add_argument("--controller", required=True, choices=sorted(controllers.CONTROLLERS),
                   help="redundancy-resolution criterion")
    p.add_argument("--weights", choices=WEIGHT_NAMES, default=None,
                   help="S of eq 96 for the synergy criteria: the model's diag M(q0) (default) or the paper's")
    p.add_argument("--duration-s", type=positive_float, default=None, metavar="T",
                   help="reach duration T [s] (default the task file's, else 1)")
    p.add_argument("--timestep-ms", type=positive_float, default=None, metavar="H",
                   help="simulation timestep h [ms] (default the model's, 1)")
    p.add_argument("--feedback", choices=["on", "off"], default="on",
                   help="off: every feedback gain of the criterion (kx, kp, kd, kq, kv, kf) at 0, open loop")
    p.add_argument("--start-rule", choices=sorted(START_RULES), default=None,
                   help="consistent (default): eq 90 from the criterion's own qd(0); rest: qd(0) = 0 on eq 90 "
                        "blended to rest at t = 0 (C2, over the first 0.2 T)")
    _add_model_args(p)
    add_json_flag(p)
    g = p.add_argument_group("logs and video")
    g.add_argument("--mcap", type=Path, metavar="FILE", help="record the run to FILE (MCAP, Foxglove schemas)")
    g.add_argument("--image-hz", type=non_negative_float, default=10.0, metavar="HZ",
                   help="camera images per simulated second in the MCAP log, at most 1/h; 0: none (default 10)")
    g.add_argument("--image-size", type=frame_size, default=(320, 240), metavar="WxH",
                   help="camera image size in the MCAP log (default 320x240)")
    g.add_argument("--video", type=Path, metavar="FILE", help="write an H.264 video of the run to FILE (.mp4)")
    g.add_argument("--video-fps", type=positive_float, default=30.0, metavar="FPS",
                   help="video frame rate, 0.001 to 1000 (default 30)")
    g.add_argument("--video-size", type=frame_size, default=(640, 480), metavar="WxH",
                   help="video frame size, even numbers (default 640x480)")
    g.add_argument("--camera", default="reach", metavar="NAME", help="model camera of the video (default reach)")
    return p


def _add_model_args(p: argparse.ArgumentParser) -> None:
    """``--model``, ``--site``, ``--attach-motors``, ``--joint-limits``, ``--start``, ``--end``, ``--task``."""
    g = p.add_argument_group("model and reach")
    g.add_argument("--model", type=Path, metavar="PATH", help="MJCF model (default the paper's arm, assets/arm4dof.xml)")
    g.add_argument("--site", metavar="NAME", help="task site, the tip (default H, else the model's only site)")
    g.add_argument("--attach-motors", type=Path, metavar="DATASHEET.toml",
                   help="replace the model's actuators by the datasheet's dcmotors (README: Any model)")
    g.add_argument("--joint-limits", choices=JOINT_LIMITS, default="model",
                   help="model (default): the model's own ranges (the paper's arm has none); human: the paper's "
                        "arm with AAOS ranges of motion (README: Joint limits)")
    g.add_argument("--start", type=point_or_rule, default=None, metavar="X,Y,Z",
                   help="start point x0 [m] (default the model's: eq 90's (1,1,1), else its keyframe's tip); "
                        "'consistent' or 'rest' is the start rule, as --start-rule")
    g.add_argument("--end", type=point, default=None, metavar="X,Y,Z",
                   help="end point xk [m] (default eq 90's (1.2,0.6,1.1), else 0.2 m along (1,1,-1)/sqrt 3 from "
                        "the keyframe's tip, or along the next reachable direction (README: Any model), also "
                        "when --start is given); on the paper's arm eq 90's bump b = (0,2,-1) m stays with any "
                        "--start and --end: a task file's bump_m sets it")
    g.add_argument("--task", type=Path, metavar="FILE",
                   help="task file (TOML) with the reach, bump_m included (README: Any model)")


def _reach_args(args: argparse.Namespace) -> dict[str, Any]:
    """The start rule and the reach keywords of ``run_reach`` from the flags, the task file under them.

    Raises:
        UsageError: When ``--start RULE`` and ``--start-rule`` disagree.
        ConfigFileError: On a bad task file (exit 2); InputFileError: on a missing one (exit 1).
    """
    rule, start_m = args.start_rule, None
    if isinstance(args.start, str):
        rule = one_start_rule(args.start, rule)
    elif args.start is not None:
        start_m = args.start
    task = {} if args.task is None else load_task(args.task)
    given = {"start_m": start_m, "end_m": args.end, "duration_s": args.duration_s}
    reach = {**task, **{k: v for k, v in given.items() if v is not None}}
    reach.setdefault("duration_s", 1.0)
    return {"start": rule or "consistent", **reach}


def _source(args: argparse.Namespace) -> ModelSource:
    return ModelSource(path=args.model, site=args.site, motors_file=args.attach_motors, joint_limits=args.joint_limits)


def _text(summary: dict[str, Any], options: dict[str, Any] | None = None) -> str:
    """The summary as aligned text; ``options`` (the controller's) adds the joint-limit options."""
    reach = summary.get("reach")
    rows = [
        *([("model, site", f"{summary['model_file']}, {summary['site']}"),
           ("joint limits, motors", f"{summary['joint_limits']}, {summary['attach_motors'] or 'as in the model'}")]
          if "model_file" in summary else []),
        *([("reach x0 -> xk [m], T [s]", f"{_point(reach['start_m'])} -> {_point(reach['end_m'])}, "
            f"{reach['duration_s']:g}")] if reach else []),
        ("controller", summary["controller"]), ("weights", summary["weights"]),
        ("duration [s]", f"{summary['duration_s']:g}"),
        ("max tip error [mm]", f"{summary['max_tip_error_m'] * 1e3:.4f}"),
        ("rms tip error [mm]", f"{summary['rms_tip_error_m'] * 1e3:.4f}"),
        ("final q [rad]", " ".join(f"{v:+.4f}" for v in summary["q_final_rad"])),
        ("peak |torque| [N m]", " ".join(f"{v:.2f}" for v in summary["peak_torque_nm"])),
        ("peak |voltage| [V]", " ".join(f"{v:.2f}" for v in summary["peak_voltage_v"])),
        ("timestep [ms]", f"{summary['timestep_s'] * 1e3:g}"),
        ("start, feedback", f"{summary['start']}, {summary['feedback']}"),
        ("electrical energy [J]", f"{summary['electrical_energy_j']:.3f}"),
        *_balance_rows(summary.get("energy_balance")),
        ("saturated steps", str(summary["saturated_steps"])),
        *([("diverged", "yes: every metric is NaN")] if summary.get("diverged") else []),
        *([("joint limits: least margin [rad], clamped, past a limit",
            f"{summary['min_limit_margin_rad']:.4f}, {summary['limit_clamped_steps']}, "
            f"{summary['limit_violated_steps']}")]
          if "limit_clamped_steps" in summary else []),
        *([("limit_gain, limit_margin, limit_clamp",
            f"{options['limit_gain']:g}, {options['limit_margin']:g}, {options['limit_clamp']}")]
          if options and "limit_clamped_steps" in summary else []),
        ("wall time [s]", f"{summary['wall_time_s']:.2f}"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _point(p: list[float]) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in p) + ")"


def _report_divergence(summary: dict[str, Any]) -> int:
    """The exit status of a finished run: 0, or 1 with a line on stderr when the simulation diverged (its
    metrics are then NaN: the state stopped being finite, or MuJoCo warned of an unstable step)."""
    if not summary.get("diverged"):
        return 0
    print(f"arm4dof run: error: the simulation diverged (a non-finite state, or MuJoCo's BADQPOS, BADQVEL or "
          f"BADQACC warning) within its {summary['duration_s']:g} s: every metric is NaN; try a smaller "
          "--timestep-ms, lower gains or a reach the arm can follow", file=sys.stderr)
    return 1


def _warn_limits(summary: dict[str, Any]) -> None:
    """A warning on stderr when the run left a joint range (the limit handling did not hold it)."""
    if summary.get("limit_violated_steps", 0) > 0:
        print(f"arm4dof run: warning: a joint was past its limit in {summary['limit_violated_steps']} samples "
              f"(least margin {summary['min_limit_margin_rad']:+.4f} rad, {summary['saturated_steps']} saturated "
              "steps): the barrier and the clamp did not hold it", file=sys.stderr)


def _balance_rows(balance: dict[str, float] | None) -> list[tuple[str, str]]:
    """The energy balance's terms [J] as summary rows, the losses (copper + friction) first."""
    if balance is None:
        return []
    return [("losses: copper + friction [J]", f"{balance_losses_j(balance):.4f}")] + [
        (f"  {key.removesuffix('_j').replace('_', ' ')} [J]", f"{value:+.4f}") for key, value in balance.items()]


def _check_outputs(args: argparse.Namespace, duration_s: float) -> None:
    """Everything about the outputs that can be known before simulating: --mcap and --video are
    different files and neither is an input (--model, --task, --attach-motors), the video's size, rate,
    camera and frame count (over ``duration_s``) are valid, its directory is writable. Nothing is created
    (the MCAP recorder checks its own file and image options when it opens)."""
    check_outputs({"--mcap": args.mcap, "--video": args.video},
                  {"--model": args.model, "--task": args.task, "--attach-motors": args.attach_motors})
    if args.video is not None:
        from arm4dof.envs.render.encoder import check_video_args, check_video_path
        from arm4dof.envs.render.video import MAX_FRAMES

        w, h = args.video_size
        check_video_path(args.video)
        check_video_args(_source(args).build()[0], width=w, height=h, fps=args.video_fps, camera=args.camera)
        if duration_s * args.video_fps > MAX_FRAMES:
            raise UsageError(f"a video of {duration_s:g} s at {args.video_fps:g} fps would have more than {MAX_FRAMES} "
                             "frames: lower --video-fps")
        check_writable(args.video, "video file")


def run(args: argparse.Namespace) -> int:
    """Run the reach and print its summary (text, or one JSON object with ``--json``); return the exit status.

    A SIGINT or SIGTERM while recording closes the MCAP file properly and returns 128 + the
    signal's number; without ``--mcap`` the command line's ``main`` maps the interrupt the same way.

    Raises:
        UsageError: Before simulating: ``--mcap`` and ``--video`` are the same file, a bad video
            size, rate or camera, or a duration whose trace would not fit in memory (exit status 2).
        OSError: An output that cannot be written (exit status 1).

    A run that diverged prints its summary (metrics NaN) and a line saying so, and returns 1.
    """
    reach = _reach_args(args)  # a bad flag or task file before anything else
    _check_outputs(args, max(reach["duration_s"], reach.get("horizon_s") or 0.0))  # before simulating, not after
    options = {"image_rate_hz": args.image_hz, "image_width": args.image_size[0],
               "image_height": args.image_size[1]}
    try:
        result = run_reach(args.controller, weights=args.weights, mcap_path=args.mcap, record_options=options,
                           feedback=args.feedback, source=_source(args), **reach,
                           timestep_s=None if args.timestep_ms is None else args.timestep_ms * 1e-3)
    except RecordingInterrupted as exc:
        print(f"arm4dof run: {exc}; {args.mcap} was closed properly", file=sys.stderr)
        return 128 + exc.signum
    if args.video is not None:
        from arm4dof.envs.render.video import write_video

        w, h = args.video_size
        frames = write_video(result.trace, args.video, fps=args.video_fps, width=w, height=h,
                             camera=args.camera, label=args.controller)
        print(f"video: {args.video} ({frames} frames, {w}x{h}, {args.video_fps:g} fps)", file=sys.stderr)
    _warn_limits(result.summary)
    if args.json:
        print(_text(result.summary, result.provenance["controller_options"]), file=sys.stderr)
        report.print_json({**result.summary, "provenance": result.provenance}, getattr(args, "json_out", None))
    else:
        print(_text(result.summary, result.provenance["controller_options"]))
    return _report_divergence(result.summary)
