"""Open against closed loop and the energy balance's residual at h = 2, 1, 0.5 and 0.25 ms.

    python benchmarks/h_study.py [--start consistent|rest] [--controllers NAME ...]

Runs :func:`arm4dof.experiments.feedback_study.run_study` (every criterion, feedback on and
off, each h) and prints its two Markdown tables, the comparison of the criteria by their
losses at 1 ms, and the wall time: the numbers in the README's tables come from here.
"""

from __future__ import annotations

import argparse
import platform

from arm4dof.experiments import feedback_study as study
from arm4dof.experiments.energy_section import losses_table
from arm4dof.experiments.paper import PAPER_CONTROLLERS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--start", choices=["consistent", "rest"], default="consistent")
    parser.add_argument("--controllers", nargs="+", default=list(PAPER_CONTROLLERS))
    args = parser.parse_args()
    rows, wall = study.timed_study(controllers=args.controllers, start=args.start)
    print(f"# start {args.start}; {platform.python_implementation()} {platform.python_version()}\n")
    print("\n".join(study.feedback_table(rows)), "\n")
    print("\n".join(study.residual_table(rows)), "\n")
    at_1ms = {r["controller"]: r for r in rows if r["feedback"] == "on" and r["timestep_s"] == 1e-3}
    print("\n".join(losses_table(at_1ms)), "\n")
    print(f"{wall:.1f} s elapsed, {study.runs_wall_s_sum(rows):.1f} s of wall time summed over {len(rows)} runs")


if __name__ == "__main__":
    from anchors import print_anchors  # the same run's anchors: benchmarks/anchors.py

    main()
    print_anchors()
