"""``arm4dof video``: replay logged joint states through the model as H.264 video (no re-simulation)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from arm4dof.experiments.argtypes import frame_size, positive_float
from arm4dof.errors import UsageError

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof video --from RUN.mcap [--from ...] --out OUT.mp4 [--grid] [--fps] [--size]``."""
    p = subparsers.add_parser("video", help="render run logs (MCAP) as H.264 video", description=__doc__)
    p.add_argument("--from", dest="sources", type=Path, action="append", required=True, metavar="RUN.mcap",
                   help="a run log; repeat it with --grid for several runs side by side")
    p.add_argument("--out", type=Path, required=True, metavar="OUT.mp4", help="output video")
    p.add_argument("--grid", action="store_true", help="tile every --from run into one video")
    p.add_argument("--columns", type=int, default=None, help="grid columns (default ceil(sqrt(n)))")
    p.add_argument("--fps", type=positive_float, default=30.0, help="frame rate (default 30)")
    p.add_argument("--size", type=frame_size, default=None, metavar="WxH",
                   help="frame size (tile size with --grid); default 640x480, 320x240 per tile")
    p.add_argument("--camera", default="reach", help="model camera (default reach)")
    return p


def run(args: argparse.Namespace) -> int:
    """Render the run(s) and say how many frames were written."""
    from arm4dof.envs.render.video import write_grid_video, write_video

    problem = ("several --from runs need --grid" if len(args.sources) > 1 and not args.grid else
               f"--columns must be >= 1, got {args.columns}" if args.columns is not None and args.columns < 1
               else None)
    if problem:
        print(f"arm4dof video: error: {problem}", file=sys.stderr)
        return UsageError.exit_status
    if args.grid:
        w, h = args.size or (320, 240)
        n = write_grid_video(args.sources, args.out, columns=args.columns, fps=args.fps, tile_width=w,
                             tile_height=h, camera=args.camera)
    else:
        w, h = args.size or (640, 480)
        n = write_video(args.sources[0], args.out, fps=args.fps, width=w, height=h, camera=args.camera,
                        label=args.sources[0].stem)
    print(f"wrote {args.out}: {n} frames at {args.fps:g} fps", file=sys.stdout)
    return 0
