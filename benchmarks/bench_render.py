"""Milliseconds per offscreen frame with the planes drawn in the render context's coarse grid and in the model's own.

    python benchmarks/bench_render.py [--repeats 7] [--frames 30] [--model arm4dof.xml]

Each repeat makes one renderer of each kind (``coarse``: as :class:`OffscreenRenderer` makes its context,
:mod:`arm4dof.envs.render.planes`; ``own``: the same with the model's own plane spacing) for each size and
setting, in turns, and times ``frames`` renders of every camera (the free one included) at a fixed pose;
the figures are medians over the repeats of each repeat's median, with the ratio own / coarse from the same
repeats. It also prints the CPU [s] of making a renderer (a GL context and MuJoCo's render context, whose
upload of the model's textures costs most of it in software OpenGL, for every new context) and
:func:`anchors.print_anchors`.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")  # one rasteriser thread, as the paper run's workers use

import mujoco
import numpy as np

from anchors import print_anchors  # benchmarks/ is the script's directory

from arm4dof.assets import load_model, model_path
from arm4dof.envs.render import planes
from arm4dof.envs.render.offscreen import OffscreenRenderer

#: (width, height, shadows and multisampling) of the cases: log images and paper.mp4's tiles, then arm4dof
#: video's default size with and without shadows.
CASES = ((320, 240, False), (640, 480, False), (640, 480, True))


def renderer(model: mujoco.MjModel, kind: str, width: int, height: int, shadows: bool) -> tuple[OffscreenRenderer, float]:
    """A renderer whose context draws the planes in the ``kind`` grid, and the CPU [s] its making took."""
    quads = planes.PLANE_QUADS_PER_SIDE
    planes.PLANE_QUADS_PER_SIDE = quads if kind == "coarse" else 10**9  # 10**9: the model's own spacing
    try:
        t0 = time.process_time()
        made = OffscreenRenderer(model, width=width, height=height, shadows=shadows, multisample=shadows)
        return made, time.process_time() - t0
    finally:
        planes.PLANE_QUADS_PER_SIDE = quads


def frame_ms(view: OffscreenRenderer, data: mujoco.MjData, frames: int) -> float:
    """Median ms of ``frames`` renders (after one untimed)."""
    view.render(data)
    times = []
    for _ in range(frames):
        t0 = time.perf_counter()
        view.render(data)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--model", default="arm4dof.xml", help="a shipped model's file name")
    args = parser.parse_args()
    model = load_model(model_path(args.model))
    data = mujoco.MjData(model)
    data.qpos[:] = np.linspace(0.3, -0.6, model.nq)
    mujoco.mj_forward(model, data)
    ms: dict[tuple, list[float]] = {}
    make_s: dict[str, list[float]] = {"coarse": [], "own": []}
    for _ in range(args.repeats):
        for width, height, shadows in CASES:
            for kind in ("coarse", "own"):
                made, cpu_s = renderer(model, kind, width, height, shadows)
                make_s[kind].append(cpu_s)
                for cam in range(-1, model.ncam):
                    view = made if cam == -1 else made.view(cam)
                    ms.setdefault((width, height, shadows, cam, kind), []).append(frame_ms(view, data, args.frames))
                made.close()
    print(f"{args.model}: ms per frame, medians over {args.repeats} repeats of {args.frames} frames "
          f"(planes.PLANE_QUADS_PER_SIDE = {planes.PLANE_QUADS_PER_SIDE})")
    print(f"{'size':>9} {'shadows':>7} {'camera':>6} {'coarse':>7} {'own':>7} {'own/coarse':>10}")
    for width, height, shadows in CASES:
        for cam in range(-1, model.ncam):
            coarse, own = (ms[(width, height, shadows, cam, kind)] for kind in ("coarse", "own"))
            ratio = statistics.median(o / c for o, c in zip(own, coarse))
            name = "free" if cam == -1 else model.camera(cam).name
            print(f"{width:>4}x{height:<4} {str(shadows):>7} {name:>6} {statistics.median(coarse):7.2f} "
                  f"{statistics.median(own):7.2f} {ratio:10.2f}")
    first = make_s["coarse"][0]
    rest = statistics.median(make_s["coarse"][1:] + make_s["own"]) if args.repeats > 1 else float("nan")
    print(f"making a renderer: {first:.3f} s CPU the first in this process, {rest:.3f} s (median) after")
    print_anchors()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
