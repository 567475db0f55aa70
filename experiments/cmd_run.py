"""``arm4dof run``: the paper's reach (eqs 90-91) closed loop in MuJoCo at 1 kHz with the DC motors.

Prints a readable summary; with ``--json`` the last stdout line is one JSON
object with the run's metrics.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import controllers
from experiments import report
from experiments.cli import positive_float
from experiments.reach import run_reach

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Declare ``arm4dof run --controller NAME [--weights model|paper] [--duration-s T] [--json]``."""
    p = subparsers.add_parser("run", help="simulate the paper's reach with one controller",
                              description=__doc__.splitlines()[0])
    p.add_argument("--controller", required=True, choices=sorted(controllers.CONTROLLERS),
                   help="redundancy-resolution criterion")
    p.add_argument("--weights", choices=["model", "paper"], default=None,
                   help="S of eq 96 for the synergy criteria: the model's diag M(q0) (default) or the paper's")
    p.add_argument("--duration-s", type=positive_float, default=1.0, metavar="T", help="reach duration T [s] (default 1)")
    p.add_argument("--json", action="store_true", help="end with one JSON object on the last line")
    return p


def _text(summary: dict[str, Any]) -> str:
    """The summary as aligned text."""
    rows = [
        ("controller", summary["controller"]), ("weights", summary["weights"]),
        ("duration [s]", f"{summary['duration_s']:g}"),
        ("max tip error [mm]", f"{summary['max_tip_error_m'] * 1e3:.4f}"),
        ("rms tip error [mm]", f"{summary['rms_tip_error_m'] * 1e3:.4f}"),
        ("final q [rad]", " ".join(f"{v:+.4f}" for v in summary["q_final_rad"])),
        ("peak |torque| [N m]", " ".join(f"{v:.2f}" for v in summary["peak_torque_nm"])),
        ("peak |voltage| [V]", " ".join(f"{v:.2f}" for v in summary["peak_voltage_v"])),
        ("electrical energy [J]", f"{summary['electrical_energy_j']:.3f}"),
        ("saturated steps", str(summary["saturated_steps"])),
        ("wall time [s]", f"{summary['wall_time_s']:.2f}"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def run(args: argparse.Namespace) -> int:
    """Run the reach and print its summary."""
    result = run_reach(args.controller, weights=args.weights, duration_s=args.duration_s)
    print(_text(result.summary))
    if args.json:
        print(json.dumps(report.jsonable(result.summary)))
    return 0
