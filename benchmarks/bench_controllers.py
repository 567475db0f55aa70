"""Median microseconds per control step of each controller: one simulation and a batch of 1024.

    python benchmarks/bench_controllers.py [--repeats 7] [--steps 200] [--batch 1024]

A control step is State build + controller call (criterion, eq 53, motor inversion).
Single: ``State.from_data`` on an ``MjData``. Batch: ``State.from_batch`` on the bound
fields of a ``mujoco.batch.Batch(persistent=True)`` (every name in ``BATCH_FIELDS``
bound before the first call). Physics stepping is excluded; the state is advanced
between timed calls so the numbers are from a live reach, not one frozen state.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco.batch import Batch


from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.base import Reference
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import BATCH_FIELDS, State
from arm4dof.envs.core.simulate import consistent_start
from arm4dof.envs.core.trajectory import HumanLikeReach


def time_single(robot: Robot, name: str, *, steps: int, repeats: int) -> np.ndarray:
    """µs per control step on one MjData, one value per repeat (median over its steps)."""
    m, reach = robot.model, HumanLikeReach()
    out = np.empty(repeats)
    for r in range(repeats):
        ctl = controllers.make(name, robot)
        data = mujoco.MjData(m)
        consistent_start(ctl, data, Reference(*reach(0.0)))
        per = np.empty(steps)
        for k in range(steps):
            mujoco.mj_step1(m, data)
            x, xd, xdd = reach(data.time)
            t0 = time.perf_counter()
            res = ctl(State.from_data(robot, data), Reference(x[None], xd[None], xdd[None]))
            per[k] = time.perf_counter() - t0
            data.ctrl[:] = res.voltage_v[0]
            mujoco.mj_step2(m, data)
        out[r] = np.median(per) * 1e6
    return out


def time_batch(robot: Robot, name: str, *, batch: int, steps: int, repeats: int) -> np.ndarray:
    """µs per control step for the whole batch, one value per repeat."""
    m, reach = robot.model, HumanLikeReach()
    out = np.empty(repeats)
    for r in range(repeats):
        sim = Batch(m, batch, 2, persistent=True)
        fields = {f: sim.bind(f) for f in BATCH_FIELDS}
        ctrl = sim.bind("ctrl")
        ctl = controllers.make(name, robot)
        data = mujoco.MjData(m)
        consistent_start(ctl, data, Reference(*reach(0.0)))
        fields["qpos"][...] = data.qpos
        fields["qvel"][...] = data.qvel
        fields["act"][...] = data.act
        sim.forward()
        per = np.empty(steps)
        for k in range(steps):
            x, xd, xdd = reach(float(fields["time"][0]))
            t0 = time.perf_counter()
            res = ctl(State.from_batch(robot, fields), Reference.of(x, xd, xdd, batch=batch))
            per[k] = time.perf_counter() - t0
            ctrl[...] = res.voltage_v
            sim.step()
            sim.forward()
        out[r] = np.median(per) * 1e6
    return out


def main() -> int:
    """Parse options, time every controller and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--batch-steps", type=int, default=20)
    parser.add_argument("--batch", type=int, default=1024)
    args = parser.parse_args()
    robot = Robot(load_model())
    print(f"mujoco {mujoco.__version__}, numpy {np.__version__}, python {platform.python_version()}, "
          f"{platform.machine()}; medians over {args.repeats} repeats")
    print(f"{'controller':<18} {'single µs/step':>15} {f'batch {args.batch} µs/step':>20} {'batch µs/sim':>13}")
    for name in sorted(controllers.CONTROLLERS):
        single = np.median(time_single(robot, name, steps=args.steps, repeats=args.repeats))
        whole = np.median(time_batch(robot, name, batch=args.batch, steps=args.batch_steps, repeats=args.repeats))
        print(f"{name:<18} {single:>15.1f} {whole:>20.1f} {whole / args.batch:>13.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
