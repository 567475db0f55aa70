"""The paper's section 4 example, closed loop in MuJoCo, once per criterion: ``arm4dof paper``.

Runs the reach of eqs 90-91 (T = 1 s) with the DC motors under the four
criteria of section 3 and the extended-Jacobian variant (eqs 13-20), and
collects per-step logs and the metrics of ``summary.json``. Writing files and
plots lives in :mod:`arm4dof.experiments.paper_outputs`; this module only runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from arm4dof.envs.render.offscreen import RendererPool
from arm4dof.experiments.reach import ReachRun, run_reach

__all__ = ["PAPER_CONTROLLERS", "PaperRun", "run_paper"]

#: The four criteria of section 3 and the extended-Jacobian variant, in the paper's order.
PAPER_CONTROLLERS = ("geometric", "extended_jacobian", "velocity", "acceleration", "energy")


@dataclass
class PaperRun:
    """One controller's run (its trace and summary).

    Attributes:
        name: Controller name.
        run: The run.
    """

    name: str
    run: ReachRun

    def metrics(self) -> dict:
        """The per-controller entry of ``summary.json``: the run's metrics and two integrals over its
        steps k = 0..K-1, h sum 1/2 qd^T M qd [J s] (eq 41) and h sum criterion [criterion s]."""
        s, tr = self.run.summary, self.run.trace
        h = float(tr.time_s[1] - tr.time_s[0]) if len(tr.time_s) > 1 else 0.0
        keys = ("q_final_rad", "max_tip_error_m", "rms_tip_error_m", "peak_torque_nm", "peak_voltage_v",
                "peak_current_a", "electrical_energy_j", "saturated_steps", "diverged", "energy_balance",
                "start", "start_rule")
        out = {k: s[k] for k in keys}
        out["weights"] = s["weights"]
        out["kinetic_energy_integral"] = float(np.sum(tr.kinetic_energy_j[:-1]) * h)
        out["criterion_integral"] = float(np.sum(tr.criterion[:-1]) * h)
        return out


def run_paper(*, weights: str = "model", horizon_s: float = 1.0, mcap_dir: Path | None = None,
              image_hz: float = 10.0, progress: Callable[[str], None] | None = None,
              start: str = "consistent") -> list[PaperRun]:
    """Run every controller of :data:`PAPER_CONTROLLERS` on the reach.

    Args:
        weights: S of eq 96 for the synergy criteria: ``"model"`` or ``"paper"``.
        horizon_s: Simulated time [s]; the reach keeps T = 1 s (a shorter horizon truncates it).
        mcap_dir: If given, each run is logged to ``<mcap_dir>/<controller>.mcap``.
        image_hz: Camera image rate of those logs [Hz]; 0 logs no images.
        progress: Called with each controller's name once its run is done.
        start: The start rule, ``"consistent"`` or ``"rest"`` (:func:`~arm4dof.experiments.reach.reach_task`).
    """
    if weights not in ("model", "paper"):
        raise ValueError(f"weights must be 'model' or 'paper', got {weights!r}")
    runs = []
    with RendererPool() as renderers:  # one GL context per camera for the five logs
        for name in PAPER_CONTROLLERS:
            w = weights if name in ("velocity", "acceleration") else None
            mcap = None if mcap_dir is None else Path(mcap_dir) / f"{name}.mcap"
            run = run_reach(name, weights=w, duration_s=1.0, horizon_s=horizon_s, mcap_path=mcap, start=start,
                            record_options={"image_rate_hz": image_hz, "renderers": renderers})
            runs.append(PaperRun(name=name, run=run))
            if progress:
                progress(name)
    return runs
