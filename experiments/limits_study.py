"""Joint limits with and without the null-space barrier, per criterion: ``python -m arm4dof.experiments.limits_study``.

Two cases, each a reach that leaves a range without the barrier:

* ``arm7``: ``tests/models/arm7.xml`` with j2 in [-0.5, 0.62] rad and j4 in [-1.4, 0] rad (set through
  ``MjSpec``), on its default reach (0.2 m along (1, 1, -1)/sqrt 3 from keyframe "home", T = 1 s); the
  synergy criteria with W = I, and extended_jacobian with its default four-row synergy;
* ``human``: the paper's arm with ``--joint-limits human`` on eq 90 (from a start strictly inside the
  ranges, :func:`~arm4dof.envs.core.model_reach.inside_start`), every criterion.

Each criterion runs three ways: barrier off and clamp off (``limit_gain=0, limit_clamp=False``: the
criterion alone; MuJoCo's own soft limit constraint still acts), barrier off with the clamp, and the
defaults (barrier and clamp). Printed per run: the least margin to a limit [rad] (negative: inside
the limit), the largest tip error [mm], the clamped and the saturated steps. The figures are
deterministic (no random input).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from arm4dof import controllers
from arm4dof.assets.build import build_model
from arm4dof.assets.human_limits import with_joint_ranges
from arm4dof.envs.core import MetricsSink, ReachTask, simulate
from arm4dof.envs.core.model_reach import model_reach

__all__ = ["ARM7_PATH", "ARM7_RANGES", "WAYS", "limited_arm7", "cases", "run_case", "study"]

#: Ranges [rad] that arm7's default reach crosses without the barrier.
ARM7_RANGES = {"j2": (-0.5, 0.62), "j4": (-1.4, 0.0)}
#: The three ways each criterion runs: label -> controller options.
WAYS = {"criterion alone": {"limit_gain": 0.0, "limit_clamp": False}, "clamp only": {"limit_gain": 0.0},
        "barrier + clamp": {}}


#: arm7 in the checkout's test models (found from this file, whatever the working directory).
ARM7_PATH = Path(__file__).resolve().parents[1] / "tests" / "models" / "arm7.xml"


def limited_arm7(path: str | Path = ARM7_PATH) -> mujoco.MjModel:
    """arm7 (default :data:`ARM7_PATH`) with :data:`ARM7_RANGES`."""
    return with_joint_ranges(mujoco.MjSpec.from_file(str(path)), ARM7_RANGES).compile()


def cases() -> dict[str, tuple[mujoco.MjModel, bool, list[str]]]:
    """Case name -> (model, whether it is the paper's arm, the criteria run on it)."""
    return {"arm7": (limited_arm7(), False, list(controllers.CONTROLLERS)),
            "human": (build_model(joint_limits="human"), True, list(controllers.CONTROLLERS))}


def run_case(model: mujoco.MjModel, paper: bool, name: str, **options: Any) -> tuple[dict[str, Any], Any]:
    """One run of criterion ``name`` on the model's reach: its metrics and its trace."""
    robot = controllers.Robot(model)
    if not paper and name in ("velocity", "acceleration"):
        options.setdefault("weights", np.eye(model.nv))
    task = ReachTask(timestep_s=model.opt.timestep, **model_reach(robot, paper=paper))
    metrics = MetricsSink.for_task(task, robot)
    trace = simulate(controllers.make(name, robot, **options), task, sinks=[metrics])
    return metrics.metrics()[0], trace


def study() -> list[dict[str, Any]]:
    """Every case, criterion and way: one row each."""
    rows = []
    for case, (model, paper, names) in cases().items():
        for name in names:
            for way, options in WAYS.items():
                m, _ = run_case(model, paper, name, **options)
                rows.append({"case": case, "criterion": name, "way": way, "margin_rad": m["min_limit_margin_rad"],
                             "max_tip_error_mm": 1e3 * m["max_tip_error_m"], "clamped_steps": m["limit_clamped_steps"],
                             "saturated_steps": m["saturated_steps"]})
    return rows


def main(argv: list[str] | None = None) -> int:
    """Print the study as a markdown table."""
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    print("| case | criterion | way | least margin [rad] | max tip error [mm] | clamped steps | saturated steps |")
    print("|---|---|---|---|---|---|---|")
    for r in study():
        print(f"| {r['case']} | {r['criterion']} | {r['way']} | {r['margin_rad']:+.4f} | {r['max_tip_error_mm']:.3f} | "
              f"{r['clamped_steps']} | {r['saturated_steps']} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
