"""``arm4dof run``: the paper's reach (eqs 90-91) closed loop in MuJoCo at 1 kHz with the DC motors.

Prints a readable summary on stdout; with ``--json`` stdout carries only one JSON object
with the run's metrics and the summary table goes to stderr. OpenGL is used only for
``--video`` and for camera images in ``--mcap`` (``--image-hz 0`` records none).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from arm4dof import controllers
from arm4dof.experiments import report
from arm4dof.experiments.argtypes import add_json_flag, frame_size, non_negative_float, positive_float
from arm4dof.envs.logs.outputs import check_outputs, check_writable
from arm4dof.envs.logs.recorder import RecordingInterrupted
from arm4dof.experiments.reach import run_reach

__all__ = ["add_parser", "run"]

DESCRIPTION = ("Simulate the paper's reach (eqs 90-91) closed loop in MuJoCo at 1 kHz with the DC motors "
               "and print its metrics. OpenGL is needed only for --video and for camera images in --mcap "
               "(--image-hz 0 records none).")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof run --controller NAME [--weights model|paper] [--duration-s T] [--json]``
    ``[--mcap FILE [--image-hz HZ] [--image-size WxH]] [--video FILE [--video-fps FPS] [--video-size WxH]]``."""
    p = subparsers.add_parser("run", help="simulate the paper's reach with one controller",
                              description=DESCRIPTION)
    p.add_argument("--controller", required=True, choices=sorted(controllers.CONTROLLERS),
                   help="redundancy-resolution criterion")
    p.add_argument("--weights", choices=["model", "paper"], default=None,
                   help="S of eq 96 for the synergy criteria: the model's diag M(q0) (default) or the paper's")
    p.add_argument("--duration-s", type=positive_float, default=1.0, metavar="T",
                   help="reach duration T [s] (default 1)")
    p.add_argument("--timestep-ms", type=positive_float, default=None, metavar="H",
                   help="simulation timestep h [ms] (default the model's, 1)")
    p.add_argument("--feedback", choices=["on", "off"], default="on",
                   help="off: every feedback gain of the criterion (kx, kp, kd, kq, kv, kf) at 0, open loop")
    p.add_argument("--start", choices=["consistent", "rest"], default="consistent",
                   help="consistent (default): eq 90 from the criterion's own qd(0); rest: qd(0) = 0 on eq 90 "
                        "blended to rest at t = 0 (C2, over the first 0.2 T)")
    add_json_flag(p)
    g = p.add_argument_group("logs and video")
    g.add_argument("--mcap", type=Path, metavar="FILE", help="record the run to FILE (MCAP, Foxglove schemas)")
    g.add_argument("--image-hz", type=non_negative_float, default=10.0, metavar="HZ",
                   help="camera images per simulated second in the MCAP log; 0: none (default 10)")
    g.add_argument("--image-size", type=frame_size, default=(320, 240), metavar="WxH",
                   help="camera image size in the MCAP log (default 320x240)")
    g.add_argument("--video", type=Path, metavar="FILE", help="write an H.264 video of the run to FILE (.mp4)")
    g.add_argument("--video-fps", type=positive_float, default=30.0, metavar="FPS",
                   help="video frame rate, at most 1000 (default 30)")
    g.add_argument("--video-size", type=frame_size, default=(640, 480), metavar="WxH",
                   help="video frame size, even numbers (default 640x480)")
    g.add_argument("--camera", default="reach", metavar="NAME", help="model camera of the video (default reach)")
    return p


def _text(summary: dict[str, Any]) -> str:
    """The summary as aligned text."""
    rows = [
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
        ("wall time [s]", f"{summary['wall_time_s']:.2f}"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _balance_rows(balance: dict[str, float] | None) -> list[tuple[str, str]]:
    """The energy balance's terms [J] as summary rows, the losses (copper + friction) first."""
    if balance is None:
        return []
    losses = balance["copper_loss_j"] + balance["friction_loss_j"]
    return [("losses: copper + friction [J]", f"{losses:.4f}")] + [
        (f"  {key.removesuffix('_j').replace('_', ' ')} [J]", f"{value:+.4f}") for key, value in balance.items()]


def _check_outputs(args: argparse.Namespace) -> None:
    """Everything about the outputs that can be known before simulating: --mcap and --video are
    different files, the video's size, rate and camera are valid, its directory is writable.
    Nothing is created (the MCAP recorder checks its own file and image options when it opens)."""
    check_outputs({"--mcap": args.mcap, "--video": args.video})
    if args.video is not None:
        from arm4dof.assets import load_model
        from arm4dof.envs.render.video import check_video_args, check_video_path

        w, h = args.video_size
        check_video_path(args.video)
        check_video_args(load_model(), width=w, height=h, fps=args.video_fps, camera=args.camera)
        check_writable(args.video, "video file")


def run(args: argparse.Namespace) -> int:
    """Run the reach and print its summary (text, or one JSON object with ``--json``); return the exit status.

    A SIGINT or SIGTERM while recording closes the MCAP file properly and returns 128 + the
    signal's number; without ``--mcap`` the command line's ``main`` maps the interrupt the same way.

    Raises:
        UsageError: Before simulating: ``--mcap`` and ``--video`` are the same file, a bad video
            size, rate or camera, or a duration whose trace would not fit in memory (exit status 2).
        OSError: An output that cannot be written (exit status 1).
    """
    _check_outputs(args)  # fail before simulating, not after
    options = {"image_rate_hz": args.image_hz, "image_width": args.image_size[0],
               "image_height": args.image_size[1]}
    try:
        result = run_reach(args.controller, weights=args.weights, duration_s=args.duration_s,
                           mcap_path=args.mcap, record_options=options, feedback=args.feedback, start=args.start,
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
    if args.json:
        print(_text(result.summary), file=sys.stderr)
        report.print_json({**result.summary, "provenance": result.provenance}, getattr(args, "json_out", None))
    else:
        print(_text(result.summary))
    return 0
