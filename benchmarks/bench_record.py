"""Cost of logging and video: recording overhead per control step, render and encode per frame.

    python benchmarks/bench_record.py [--duration-s 1.0] [--repeats 3]

Times every call of the MCAP recorder sink in a closed-loop run of the paper's reach
(velocity criterion, 1 kHz): without images, and with 10 Hz 320x240 JPEG images from
every model camera. Image steps are rare, so for those runs the mean per step is printed
next to the median. Video: ``TracedRenderer.render_traced`` and ``VideoEncoder.write``
per frame at 640x480. Every number is a median over all calls of all repeats [ms].
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np


from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.envs.core import DataStepper, ReachTask, Rollout, TraceSink
from arm4dof.envs.logs.provenance import mcap_metadata, provenance
from arm4dof.envs.logs.recorder import Recorder
from arm4dof.envs.logs.sink import McapSink
from arm4dof.envs.render.encoder import VideoEncoder
from arm4dof.envs.render.video import TracedRenderer, as_trajectory, render_frames


class _Timed:
    """A sink that times another sink's calls."""

    def __init__(self, sink) -> None:
        self.sink, self.times = sink, []

    def __call__(self, record) -> None:
        t0 = time.perf_counter()
        self.sink(record)
        self.times.append(time.perf_counter() - t0)


def record_times_ms(duration_s: float, image_rate_hz: float, tmp: Path) -> tuple[np.ndarray, float, object]:
    """Per-sample recorder-sink times [ms], the rest of the control step [ms] and the trace of one run."""
    model = load_model()
    ctrl = controllers.make("velocity", controllers.Robot(model))
    task = ReachTask(timestep_s=model.opt.timestep, duration_s=duration_s)
    trace = TraceSink(ctrl.robot)
    with Recorder(tmp / "bench.mcap", model, metadata=mcap_metadata(provenance(model, controller="velocity", options=ctrl.options(), start_rule=None, seed=None)),
                  image_rate_hz=image_rate_hz) as rec:
        timed = _Timed(McapSink(rec))
        t0 = time.perf_counter()
        Rollout(DataStepper(model, ctrl.robot), task, ctrl, sinks=[trace, timed]).run()
        total = time.perf_counter() - t0
    times = timed.times
    return np.array(times) * 1e3, (total - sum(times)) / len(times) * 1e3, trace.trace()


def video_times_ms(trace, tmp: Path, frames: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame render and encode times [ms] at 640x480, 30 fps."""
    model = load_model()
    renderer = TracedRenderer(model, width=640, height=480, camera="reach")
    enc = VideoEncoder(tmp / "bench.mp4", width=640, height=480, fps=30)
    render, encode = [], []
    stream = render_frames(as_trajectory(trace, model), renderer, fps=30, n_frames=frames)
    try:
        while True:
            t0 = time.perf_counter()
            frame = next(stream, None)
            t1 = time.perf_counter()
            if frame is None:
                break
            enc.write(frame)
            render.append(t1 - t0)
            encode.append(time.perf_counter() - t1)
    finally:
        enc.close()
        renderer.close()
    return np.array(render) * 1e3, np.array(encode) * 1e3


def main() -> int:
    """Run the benchmark and print medians."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"MuJoCo {mujoco.__version__}; medians over every call of {args.repeats} repeats")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for label, rate in (("no images", 0.0), ("10 Hz 320x240 images, all cameras", 10.0)):
            runs = [record_times_ms(args.duration_s, rate, tmp) for _ in range(args.repeats)]
            rec = np.concatenate([r[0] for r in runs])
            plain = float(np.median([r[1] for r in runs]))
            print(f"recording overhead per step, {label}: median {np.median(rec):.4f} ms, "
                  f"mean {rec.mean():.4f} ms (control step without it: {plain:.4f} ms)")
        render, encode = video_times_ms(runs[0][2], tmp)
        print(f"video 640x480: render {np.median(render):.2f} ms/frame, encode {np.median(encode):.2f} ms/frame")
    return 0


if __name__ == "__main__":
    from anchors import print_anchors  # the same run's anchors: benchmarks/anchors.py

    status = main()
    print_anchors()
    sys.exit(status)
