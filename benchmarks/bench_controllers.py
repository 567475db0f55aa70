"""Median microseconds per control step of each controller: one simulation and a batch of 1024.

    python benchmarks/bench_controllers.py [--repeats 7] [--steps 200] [--batch 1024]

A control step is the rollout's ``control()``: the State build, the divergence test, the
reference, the controller (criterion, eq 53, motor inversion) and the write of the
voltages, the same code as ``arm4dof run`` (single: a ``DataStepper``) and campaigns
(batch: a ``BatchStepper``). Physics stepping (``advance``) is excluded; the state is
advanced between timed calls so the numbers are from a live reach, not one frozen state.

A criterion whose kernel ends the step itself (``ENDS_STEP``: the resolution, eq 53 and the motor
inversion in one compiled call) is also timed with that turned off (``general``: the resolution's call,
then ``motor.command``'s), so the gain of the one call is a ratio from one run. Each repeat times every
case once, in turns, and the plain numpy step of ``anchors.py`` with them; the figures are medians.
"""

from __future__ import annotations

import argparse
import platform
import time

import mujoco
import numpy as np

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.robot import Robot
from arm4dof.envs.core import BatchStepper, DataStepper, ReachTask, Rollout

from anchors import numpy_loop_us  # benchmarks/ is the script's directory


def time_control(robot: Robot, name: str, *, batch: int, steps: int, general: bool = False) -> float:
    """µs per control step of the whole batch (a DataStepper for batch 1), the median over ``steps`` steps of
    a new rollout; ``general``: with the criterion's one-call step turned off (``ENDS_STEP``)."""
    stepper = DataStepper(robot.model, robot) if batch == 1 else BatchStepper(robot.model, batch, nthread=2,
                                                                              robot=robot)
    task = ReachTask(timestep_s=robot.model.opt.timestep, batch_size=batch)
    rollout = Rollout(stepper, task, controllers.make(name, robot))
    rollout.policy.ENDS_STEP = rollout.policy.ENDS_STEP and not general
    rollout.start()
    per = np.empty(steps)
    for k in range(steps):
        t0 = time.perf_counter()
        rollout.control()
        per[k] = time.perf_counter() - t0
        rollout.advance()
    return float(np.median(per) * 1e6)


def time_all(robot: Robot, args: argparse.Namespace) -> dict[tuple[str, int, str], list[float]]:
    """``{(criterion, batch, path): [µs per repeat]}``, path ``"step"`` or ``"general"`` (criteria that end their
    step in one call), and ``("numpy", 1, "anchor")``: the plain numpy step. Every repeat times every case once,
    in turns, so that a slow spell of the machine falls on all of them alike."""
    cases = [(name, batch, path) for name in sorted(controllers.CONTROLLERS) for batch in (1, args.batch)
             for path in (("step", "general") if controllers.make(name, robot).ENDS_STEP else ("step",))]
    out: dict[tuple[str, int, str], list[float]] = {case: [] for case in [*cases, ("numpy", 1, "anchor")]}
    for _ in range(args.repeats):
        for name, batch, path in cases:
            steps = args.steps if batch == 1 else args.batch_steps
            out[(name, batch, path)].append(time_control(robot, name, batch=batch, steps=steps,
                                                         general=path == "general"))
        out[("numpy", 1, "anchor")].append(numpy_loop_us(steps=args.steps, repeats=1))
    return out


#: Issue 15's goal 1 [µs], with the plain numpy step it was set beside (34 µs on the day it was measured): the
#: ratios to that anchor are what carries over to another host.
GOAL_US = {"geometric": 15.0, "velocity": 15.0, "acceleration": 15.0, "energy": 30.0, "extended_jacobian": 30.0}
GOAL_NUMPY_US = 34.0


def print_goal(single_us: dict[str, float], numpy_us: float) -> None:
    """Each criterion's single step against goal 1, in µs and as a fraction of the plain numpy step timed in the
    same turns."""
    print(f"\ngoal 1 (issue 15): single step <= goal µs, i.e. <= goal / {GOAL_NUMPY_US:.0f} of the plain numpy step "
          f"(its anchor when the goal was set); the numpy step in the same turns: {numpy_us:.1f} µs (median)")
    for name, goal in GOAL_US.items():
        us, ratio, limit = single_us[name], single_us[name] / numpy_us, goal / GOAL_NUMPY_US
        print(f"  {name:<18} {us:6.1f} µs (goal {goal:4.0f}: {'met' if us <= goal else 'not met'})   "
              f"{ratio:5.2f} of numpy (goal {limit:.2f}: {'met' if ratio <= limit else 'not met'})")


def main() -> dict[str, float]:
    """Parse options, time every controller and print the table; return each single step's µs."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--batch-steps", type=int, default=20)
    parser.add_argument("--batch", type=int, default=1024)
    args = parser.parse_args()
    robot = Robot(load_model())
    print(f"mujoco {mujoco.__version__}, numpy {np.__version__}, python {platform.python_version()}, "
          f"{platform.machine()}; medians over {args.repeats} repeats")
    print(f"{'controller':<18} {'single µs/step':>15} {'general':>8} {'ratio':>6} {f'batch {args.batch} µs/step':>20} "
          f"{'general':>8} {'ratio':>6} {'batch µs/sim':>13}")
    times = {case: float(np.median(values)) for case, values in time_all(robot, args).items()}
    singles: dict[str, float] = {}
    for name in sorted(controllers.CONTROLLERS):
        cells = []
        for batch in (1, args.batch):
            step, general = times[(name, batch, "step")], times.get((name, batch, "general"))
            cells.append((step, "-" if general is None else f"{general:.1f}",
                          "-" if general is None else f"{step / general:.2f}"))
        (single, g1, r1), (whole, g2, r2) = cells
        singles[name] = single
        print(f"{name:<18} {single:>15.1f} {g1:>8} {r1:>6} {whole:>20.1f} {g2:>8} {r2:>6} {whole / args.batch:>13.2f}")
    singles["numpy"] = times[("numpy", 1, "anchor")]
    print("general: the same step ended by motor.command after the resolution's call (ENDS_STEP off), in turns; "
          "ratio = one call / general")
    return singles


if __name__ == "__main__":
    from anchors import print_anchors  # the same run's anchors: benchmarks/anchors.py

    singles = main()
    print_anchors()
    print_goal(singles, singles.pop("numpy"))
