"""``arm4dof video``: replay logged joint states through the model as H.264 video (no re-simulation)."""

from __future__ import annotations

import argparse
from pathlib import Path

from arm4dof.errors import UsageError
from arm4dof.experiments.argtypes import frame_size, positive_float, positive_int, output_path

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof video --from RUN.mcap [--from ...] --out OUT.mp4 [--grid] [--fps] [--size]``."""
    p = subparsers.add_parser(
        "video", help="render run logs (MCAP) as H.264 video",
        description="Replay the joint states logged in MCAP run logs through the model as H.264 video "
                    "(no re-simulation); needs OpenGL (EGL or OSMesa).")
    p.add_argument("--from", dest="sources", type=Path, action="append", required=True, metavar="RUN.mcap",
                   help="a run log; repeat it with --grid for several runs side by side")
    p.add_argument("--out", type=output_path, required=True, metavar="OUT.mp4", help="output video")
    p.add_argument("--grid", action="store_true", help="tile every --from run into one video")
    p.add_argument("--columns", type=positive_int, default=None, metavar="N",
                   help="grid columns (default ceil(sqrt(n)))")
    p.add_argument("--fps", type=positive_float, default=30.0, metavar="FPS",
                   help="frame rate, 0.001 to 1000 (default 30)")
    p.add_argument("--size", type=frame_size, default=None, metavar="WxH",
                   help="frame size (tile size with --grid); default 640x480, 320x240 per tile")
    p.add_argument("--camera", default=None, metavar="NAME",
                   help="model camera (default reach, or the free camera of a model without one)")
    p.add_argument("--model", type=Path, default=None, metavar="MODEL.xml",
                   help="replay on this MJCF model (as it is) instead of the one the log names; its joints must "
                        "have the logged names")
    return p


def run(args: argparse.Namespace) -> int:
    """Render the run(s) and say how many frames were written; return 0.

    Each log is replayed on the model it was recorded on (the ``model_file`` of its metadata, rebuilt with
    its motors and joint ranges, if it still compiles to the recorded ``model_sha256``; the shipped arm for
    a log that names none), or on ``--model`` as it is; the tiles of a grid share one model.

    The video is written through a temporary file and renamed: a failure leaves no file (or the
    previous one) at ``--out``.

    Raises:
        UsageError: If several --from runs are given without --grid, if --out is the same file
            as a --from log (same path, hard link or symlink), or on a bad size, rate or camera
            (exit status 2).
        McapFileError: If a log is missing, not MCAP or corrupt, or has samples that cannot be replayed
            (exit status 1).
        ModelFileError: If the model a log names (or ``--model``) is missing or has changed (exit status 1).
        GLBackendError: If no OpenGL backend works (exit status 1).
    """
    from arm4dof.assets import load_model
    from arm4dof.envs.logs.outputs import check_outputs
    from arm4dof.envs.render.grid import write_grid_video
    from arm4dof.envs.render.video import write_video

    if len(args.sources) > 1 and not args.grid:
        raise UsageError("several --from runs need --grid")
    check_outputs({"--out": args.out}, {"--from": args.sources, "--model": args.model})
    model = None if args.model is None else load_model(args.model)
    if args.grid:
        w, h = args.size or (320, 240)
        n = write_grid_video(args.sources, args.out, columns=args.columns, fps=args.fps, tile_width=w,
                             tile_height=h, camera=args.camera, model=model)
    else:
        w, h = args.size or (640, 480)
        n = write_video(args.sources[0], args.out, fps=args.fps, width=w, height=h, camera=args.camera,
                        label=args.sources[0].stem, model=model)
    print(f"wrote {args.out}: {n} frames at {args.fps:g} fps")
    return 0
