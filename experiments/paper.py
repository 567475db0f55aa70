"""The paper's section 4 example, closed loop in MuJoCo, once per criterion: ``arm4dof paper``.

Runs the reach of eqs 90-91 (T = 1 s) with the DC motors under the four
criteria of section 3, the extended-Jacobian variant (eqs 13-20) and eq 64's
regularised variant, and collects per-step logs and the metrics of ``summary.json``.
The energy runs carry an :class:`~arm4dof.experiments.energy_study.Eq64Probe` (eq 64's
optimum at each of their states); :func:`paper_check` sets the velocity criterion's q(T)
beside the dynamics-free joint path of eq 50 for both S. Writing files and plots lives
in :mod:`arm4dof.experiments.paper_outputs`; this module only runs.
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.weights import WEIGHT_NAMES
from arm4dof.envs.core.start import REST_BLEND
from arm4dof.envs.core.trajectory import HumanLikeReach
from arm4dof.envs.render.offscreen import process_renderers
from arm4dof.errors import UsageError
from arm4dof.experiments.energy_study import Eq64Probe
from arm4dof.experiments.kinematic_reference import kinematic_q_final
from arm4dof.experiments.paper_pool import PaperPool
from arm4dof.experiments.reach import ReachRun, controller_options, run_reach

__all__ = ["PAPER_CONTROLLERS", "PaperRun", "check_run", "other_weights", "paper_check", "paper_run", "run_paper",
           "submit_paper"]

#: The four criteria of section 3, the extended-Jacobian variant and eq 64's regularised
#: variant, in the paper's order.
PAPER_CONTROLLERS = ("geometric", "extended_jacobian", "velocity", "acceleration", "energy", "energy_regularised")
#: The runs that carry an eq 64 probe.
_PROBED = ("energy", "energy_regularised")


@dataclass
class PaperRun:
    """One controller's run (its trace and summary).

    Attributes:
        name: Controller name.
        run: The run.
    """

    name: str
    run: ReachRun
    eq64_excess: dict | None = None
    sgn: dict | None = None

    def metrics(self) -> dict:
        """The per-controller entry of ``summary.json``: the run's metrics and two integrals over its
        steps k = 0..K-1, h sum 1/2 qd^T M qd [J s] (eq 41) and h sum criterion [criterion s]."""
        s, tr = self.run.summary, self.run.trace
        h = s["timestep_s"]  # the run's h, as the metrics sink integrates with it (not re-derived from the samples)
        keys = ("q_final_rad", "max_tip_error_m", "rms_tip_error_m", "peak_torque_nm", "peak_voltage_v",
                "peak_current_a", "electrical_energy_j", "saturated_steps", "diverged", "energy_balance",
                "start", "start_rule")
        out = {k: s[k] for k in keys}
        out["weights"] = s["weights"]
        out["options"] = self.run.provenance["controller_options"]
        if self.eq64_excess is not None:
            out["eq64_excess_over_optimum"], out["sgn_iteration_at_its_states"] = self.eq64_excess, self.sgn
        out["kinetic_energy_start_j"] = float(tr.kinetic_energy_j[0])
        out["qd_final_norm_rad_s"] = float(np.linalg.norm(tr.qd_rad_s[-1]))
        out["kinetic_energy_integral"] = float(np.sum(tr.kinetic_energy_j[:-1]) * h)
        out["criterion_integral"] = float(np.sum(tr.criterion[:-1]) * h)
        return out


def run_paper(*, weights: str = "model", horizon_s: float = 1.0, mcap_dir: Path | None = None,
              image_hz: float = 10.0, progress: Callable[[str], None] | None = None,
              start: str = "consistent", pool: PaperPool | None = None) -> list[PaperRun]:
    """Run every controller of :data:`PAPER_CONTROLLERS` on the reach.

    Args:
        weights: S of eq 96 for the synergy criteria: ``"model"`` or ``"paper"``.
        horizon_s: Simulated time [s]; the reach keeps T = 1 s (a shorter horizon truncates it).
        mcap_dir: If given, each run is logged to ``<mcap_dir>/<controller>.mcap``.
        image_hz: Camera image rate of those logs [Hz]; 0 logs no images.
        progress: Called with each controller's name once its run is done.
        start: The start rule, ``"consistent"`` or ``"rest"`` (:func:`~arm4dof.experiments.reach.reach_task`).
        pool: Run the criteria in these worker processes (:func:`submit_paper`); default one after another here.
    """
    if pool is not None:
        futures = submit_paper(pool, weights=weights, horizon_s=horizon_s, mcap_dir=mcap_dir, image_hz=image_hz,
                               start=start)
        runs = []
        for name, future in futures.items():
            runs.append(future.result())
            if progress:
                progress(name)
        return runs
    _check_weights(weights)
    runs = []
    for name in PAPER_CONTROLLERS:
        runs.append(paper_run(name, weights=weights, horizon_s=horizon_s, mcap_dir=mcap_dir, image_hz=image_hz,
                              start=start))
        if progress:
            progress(name)
    return runs


def submit_paper(pool: PaperPool, *, weights: str = "model", horizon_s: float = 1.0, mcap_dir: Path | None = None,
                 image_hz: float = 10.0, start: str = "consistent") -> dict[str, Future]:
    """Submit :func:`paper_run` of every controller to ``pool``, the costliest (the probed energy runs)
    first; return the futures in the order of :data:`PAPER_CONTROLLERS`."""
    _check_weights(weights)
    order = sorted(PAPER_CONTROLLERS, key=lambda n: n not in _PROBED)
    futures = {name: pool.submit(paper_run, name, weights=weights, horizon_s=horizon_s, mcap_dir=mcap_dir,
                                 image_hz=image_hz, start=start) for name in order}
    return {name: futures[name] for name in PAPER_CONTROLLERS}


def _check_weights(weights: str) -> None:
    """Refuse an S of eq 96 other than the model's or the paper's.

    Raises:
        UsageError: Naming the value (a ``ValueError``).
    """
    if weights not in WEIGHT_NAMES:
        raise UsageError(f"weights must be {' or '.join(map(repr, WEIGHT_NAMES))}, got {weights!r}")


def paper_run(name: str, *, weights: str, horizon_s: float, mcap_dir: Path | None, image_hz: float,
              start: str) -> PaperRun:
    """One controller's run of :func:`run_paper` (its MCAP log's images drawn by this process's
    renderers, :func:`~arm4dof.envs.render.offscreen.process_renderers`)."""
    w = weights if name in ("velocity", "acceleration") else None
    mcap = None if mcap_dir is None else Path(mcap_dir) / f"{name}.mcap"
    probe = _probe(name) if name in _PROBED else None
    run = run_reach(name, weights=w, duration_s=1.0, horizon_s=horizon_s, mcap_path=mcap, start=start,
                    record_options={"image_rate_hz": image_hz, "renderers": process_renderers()},
                    sinks=[probe] if probe else ())
    return PaperRun(name=name, run=run, eq64_excess=probe.excess() if probe else None,
                    sgn=probe.tally.summary() if probe else None)


def _probe(name: str) -> Eq64Probe:
    """Eq 64 as printed, posed with the options ``name`` runs with, on the shipped arm."""
    robot = controllers.Robot(load_model())
    return Eq64Probe(robot, controllers.make(name, robot, **controller_options(name, None)[0]))


def paper_check(runs: list[PaperRun], *, weights: str, start: str = "consistent",
                other_q_final_rad: list[float] | None = None) -> dict:
    """The velocity criterion's q(T) against the dynamics-free joint path of eq 50 (RK4,
    :func:`~arm4dof.experiments.kinematic_reference.kinematic_q_final`) for both S of eq 96:
    the run of ``weights`` from ``runs`` and one more closed-loop run with the other S
    (:func:`check_run`; ``other_q_final_rad``: its q(T), if it was run already, say in a worker).

    Both are taken at the runs' last sample (T, or the shorter horizon of the runs).

    Returns ``{S: {"kinematic_q_final_rad", "closed_loop_q_final_rad", "difference_rad", "time_s"}}``.
    """
    out, model = {}, load_model()
    velocity = next(r for r in runs if r.name == "velocity")
    horizon = velocity.run.provenance["horizon_s"]  # K h: the reach's T, or the shorter horizon asked for
    reach = HumanLikeReach(rest_blend=REST_BLEND if start == "rest" else 0.0)  # the reference the runs followed
    for s in ("model", "paper"):
        if s == weights:
            q_run = velocity.run.summary["q_final_rad"]
        else:
            q_run = check_run(s, horizon, start) if other_q_final_rad is None else other_q_final_rad
        q_kin = kinematic_q_final(model, weights=s, until_s=horizon, reach=reach)
        out[s] = {"kinematic_q_final_rad": q_kin.tolist(), "closed_loop_q_final_rad": list(q_run),
                  "difference_rad": float(np.abs(np.asarray(q_run) - q_kin).max()), "time_s": horizon,
                  "reference": "eq 90 blended to rest" if start == "rest" else "eq 90"}
    return out


def check_run(weights: str, horizon_s: float, start: str) -> list[float]:
    """q(T) [rad] of the velocity criterion's closed-loop run with S = ``weights`` up to ``horizon_s`` (the
    paper runs' horizon gives the same samples), for :func:`paper_check`."""
    run = run_reach("velocity", weights=weights, duration_s=1.0, horizon_s=horizon_s, start=start)
    return run.summary["q_final_rad"]


def other_weights(weights: str) -> str:
    """The S of eq 96 that :func:`paper_check` runs besides ``weights``."""
    return "paper" if weights == "model" else "model"
