"""The start's inverse kinematics on limited models: how often Newton alone lands outside a joint range, and
what ``solve_ik`` costs.

    python benchmarks/bench_start_ik.py [--points 40] [--seed 7]

For the shipped arm with the human ranges and for panda, targets are the tips of random joint angles, drawn
``points`` at a time from one generator (``--seed``), either inside every range ("in-range q") or anywhere in
[-pi, pi] ("any q"). For each set this prints:

* the fraction of targets that 100 Newton steps of the minimum-norm pseudoinverse from ``qpos0`` (the first
  attempt of ``solve_ik``) reach with a joint outside its range;
* ``solve_ik``'s answers still outside a range (points it could reach only there, or not find inside), and
  the targets it refused (Newton missed them and no seed reached them inside the ranges);
* ``solve_ik``'s wall time per target [ms]: median, 90th percentile and worst.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import mujoco
import numpy as np

from anchors import print_anchors
from arm4dof.assets.build import build_model, task_site
from arm4dof.controllers import Robot
from arm4dof.envs.core.start import UnreachableTargetError, newton_ik, outside_ranges, solve_ik

ROOT = Path(__file__).resolve().parents[1]
MODELS = (("assets/arm4dof.xml", "human"), ("assets/panda.xml", "model"))


def tip_m(robot: Robot, q_rad: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(robot.model)
    data.qpos[:] = q_rad
    mujoco.mj_kinematics(robot.model, data)
    return data.site_xpos[robot.site_id].copy()


def one_set(robot: Robot, qs: np.ndarray) -> str:
    """The line of one set of joint angles: Newton outside, solve_ik outside, solve_ik's times."""
    newton_out = solved_out = refused = 0
    times_ms = []
    for q_in in qs:
        target = tip_m(robot, q_in)
        q_newton, residual_m = newton_ik(robot, mujoco.MjData(robot.model), target, robot.model.qpos0)
        newton_out += residual_m <= 1e-9 and bool(outside_ranges(robot, q_newton).any())
        start = time.perf_counter()
        try:
            q = solve_ik(robot, mujoco.MjData(robot.model), target)
        except UnreachableTargetError:  # reached from none of its seeds inside the ranges, nor by Newton
            q = None
        times_ms.append((time.perf_counter() - start) * 1e3)
        refused += q is None
        solved_out += q is not None and bool(outside_ranges(robot, q).any())
    n = len(qs)
    return (f"Newton outside {newton_out}/{n} ({100 * newton_out / n:.0f} %), solve_ik outside {solved_out}/{n}, "
            f"refused {refused}/{n}, "
            f"solve_ik {statistics.median(times_ms):.1f} ms median, {np.percentile(times_ms, 90):.1f} p90, "
            f"{max(times_ms):.1f} worst")


def main() -> int:
    """Parse options, time each model's two sets and print them with the anchors."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=40)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    if args.points < 1:
        parser.error("--points must be >= 1")
    for path, limits in MODELS:
        model = build_model(ROOT / path, joint_limits=limits)
        robot = Robot(model, site=task_site(model))
        lim = robot.limits
        rng = np.random.default_rng(args.seed)
        inside = rng.uniform(np.where(lim.limited, lim.low_rad, -np.pi), np.where(lim.limited, lim.high_rad, np.pi),
                             (args.points, model.nv))
        anywhere = rng.uniform(-np.pi, np.pi, (args.points, model.nv))
        for label, qs in (("in-range q", inside), ("any q", anywhere)):
            print(f"{path} ({limits} ranges), {label}: {one_set(robot, qs)}")
    print_anchors()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
