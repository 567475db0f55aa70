"""CPU of the parts of ``arm4dof paper`` that s6paper changed, each measured on its own, for two checkouts.

    python benchmarks/bench_paper_parts.py [--base-pkg DIR] [--repeats 5]

Each part runs in a fresh process per checkout (this one, and ``--base-pkg``'s ``arm4dof`` if given),
in turns, and prints the median and range of its CPU time [s] (process_time, plus the waited-for
children's for the encoder):

- ``render context``: a second camera's renderer in a worker's pool (a view of the first since
  s6paper, a new GL and MuJoCo render context before);
- ``log messages``: one run's 1001 samples written by a Recorder without images;
- ``joints.csv``: the paper run's joints.csv (6 runs of 1001 samples);
- ``encode 96 frames``: paper.mp4's encoder on 96 random-ish 960x480 frames (ffmpeg's CPU included);
- ``96 frames back``: 12 chunks of 8 frames of 960x480 from 2 forked workers, as paper.mp4's come
  back (through SharedFrames where the checkout has it, else pickled), this process's CPU plus the
  workers'.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys

_PART = r'''
import os, resource, sys, tempfile, time
os.environ.setdefault("LP_NUM_THREADS", "1")
import mujoco, numpy as np
from arm4dof.assets import load_model
part = sys.argv[1]

def children():
    u = resource.getrusage(resource.RUSAGE_CHILDREN)
    return u.ru_utime + u.ru_stime

def runs():
    from arm4dof.experiments.paper import paper_run
    kw = dict(weights="model", horizon_s=1.0, mcap_dir=None, image_hz=0.0, start="consistent")
    return [paper_run("velocity", **kw)] * 6  # the rows of six runs

class Plan:  # what GridJobs reads of a plan
    n_frames, size = 96, (960, 480)

def chunk_frames(plan, first, stop):  # in place of drawing them (module level: pickled by name)
    return CHUNK

def frames(n):
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (480, 960, 3), dtype=np.uint8)
    return [np.roll(base, 7 * k, axis=1) for k in range(n)]

if part == "render context":
    from arm4dof.envs.render.offscreen import RendererPool
    from arm4dof.envs.render.video import TracedRenderer
    pool, m = RendererPool(), load_model()
    pool.get(m, width=320, height=240, camera="reach", shadows=False, multisample=False, kind=TracedRenderer)
    t0 = time.process_time()
    pool.get(m, width=320, height=240, camera="top", shadows=False, multisample=False, kind=TracedRenderer)
    spent = time.process_time() - t0
elif part == "log messages":
    from arm4dof.envs.logs import foxglove as fx
    from arm4dof.envs.logs.recorder import Recorder
    m = load_model(); d = mujoco.MjData(m); mujoco.mj_forward(m, d); rng = np.random.default_rng(0)
    samples = [fx.StepSample(time_s=k * 1e-3, q_rad=rng.normal(size=4), qd_rad_s=rng.normal(size=4),
                             torque_nm=rng.normal(size=4), voltage_v=rng.normal(size=4), current_a=rng.normal(size=4),
                             tip_m=rng.normal(size=3), ref_m=rng.normal(size=3), tip_quat=np.array([1.0, 0, 0, 0]),
                             criterion=1.0, damping=0.0, saturated=np.zeros(4, bool)) for k in range(1001)]
    rec = Recorder(os.path.join(tempfile.mkdtemp(), "run.mcap"), m, controller="velocity", handle_signals=False)
    t0 = time.process_time()
    for s in samples:
        rec.write_sample(d, s)
    rec.close()
    spent = time.process_time() - t0
elif part == "joints.csv":
    from arm4dof.experiments.paper_outputs import write_joints_csv
    r = runs()
    t0 = time.process_time()
    write_joints_csv(Path(tempfile.mkdtemp()), r)
    spent = time.process_time() - t0
elif part == "encode 96 frames":
    from arm4dof.envs.render.encoder import VideoEncoder
    f = frames(96)
    t0, c0 = time.process_time(), children()
    enc = VideoEncoder(os.path.join(tempfile.mkdtemp(), "v.mp4"), width=960, height=480, fps=24.0)
    for x in f:
        enc.write(x)
    enc.close()
    spent = time.process_time() - t0 + children() - c0
elif part == "96 frames back":
    from concurrent.futures import Future, ProcessPoolExecutor
    from multiprocessing import get_context
    from arm4dof.envs.render import grid
    CHUNK = frames(8)
    grid.grid_frames = chunk_frames
    try:
        from arm4dof.experiments.paper_outputs import video_frames_memory
        shared = video_frames_memory()
        make = lambda submit: grid.GridJobs(Plan(), submit, shared)
    except ImportError:
        make = lambda submit: grid.GridJobs(Plan(), submit)
    with ProcessPoolExecutor(2, mp_context=get_context("fork")) as ex:
        ex.submit(int).result()  # the workers are up
        t0, c0 = time.process_time(), children()
        n = sum(1 for _ in make(ex.submit)._frames())
    spent = time.process_time() - t0 + children() - c0  # the workers ended with the pool: their CPU is in
print(spent)
'''

PARTS = ("render context", "log messages", "joints.csv", "encode 96 frames", "96 frames back")


def _once(pkg: str, part: str) -> float:
    env = {**os.environ, "PYTHONPATH": pkg}
    out = subprocess.run([sys.executable, "-c", "from pathlib import Path\n" + _PART, part], env=env,
                         capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> int:
    """Time each part for this checkout and the base, alternating; print medians and ranges."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base-pkg", metavar="DIR")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    from bench_paper import _pkg_dir

    cases = {"this": _pkg_dir()}
    if args.base_pkg:
        cases["base"] = args.base_pkg
    load0 = os.getloadavg()[0]
    print(f"CPU [s] of each part, {args.repeats} fresh processes per checkout, load average {load0:.1f} before")
    for part in PARTS:
        spent = {name: [] for name in cases}
        for _ in range(args.repeats):
            for name, pkg in cases.items():
                spent[name].append(_once(pkg, part))
        cells = "   ".join(f"{name} {statistics.median(v):.3f} ({min(v):.3f}-{max(v):.3f})" for name, v in spent.items())
        print(f"  {part:<18} {cells}")
    print(f"load average {os.getloadavg()[0]:.1f} after")
    return 0


if __name__ == "__main__":
    sys.exit(main())
