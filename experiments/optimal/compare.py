"""Each whole-reach optimum beside its local run: the same integral over both, and the optimum played back.

For a criterion: the local closed-loop run (:data:`~arm4dof.experiments.optimal.LOCAL_RUN`, ``arm4dof run``'s
defaults) has its logged q(t) fitted by the optimiser's own spline on its grid
(:meth:`~arm4dof.controllers.playback.JointSpline.fit`) and is costed by :func:`~.costs.path_cost`; the
optimum (:func:`~.problem.solve_whole_reach`, started from that spline) is costed by the same function
on its own knots; then the optimum is played back in MuJoCo through the
motors (:class:`~arm4dof.controllers.playback.PlaybackController` on the one closed loop of
:func:`~arm4dof.experiments.reach.run_reach`), whose metrics sink gives the tip error and energy balance.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import mujoco
import numpy as np

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.playback import JointSpline, PlaybackController
from arm4dof.envs.core.start import start_angles
from arm4dof.envs.core.trajectory import HumanLikeReach
from arm4dof.errors import UsageError
from arm4dof.experiments.reach import ReachRun, controller_options, run_reach

from . import CRITERIA, LOCAL_RUN, require_casadi
from .costs import gauss_points, path_cost, samples_of_trace
from .model import SymbolicArm
from .problem import END_RULES, Optimum, SolverSettings, check_problem, solve_whole_reach

__all__ = ["Comparison", "compare_criteria", "check_criteria", "dense_path_error_m", "PATH_TOLERANCE_M",
           "DENSE_POINTS_PER_INTERVAL"]

#: Largest distance [m] of the optimum's spline from eq 90 between the knots that the comparison accepts as
#: "the tip follows eq 90"; above it the entry says so (``within_tolerance`` false) and the command warns.
PATH_TOLERANCE_M = 1e-4
#: Points per interval at which the spline's distance from eq 90 is measured.
DENSE_POINTS_PER_INTERVAL = 20
#: The local-cost estimator compared with the optimum (of :meth:`_Setting.local_costs`'s, all recorded).
LOCAL_ESTIMATOR = "spline_fit"


@dataclass
class Comparison:
    """One criterion: its local run, its optimum, the optimum's playback and both costs."""

    criterion: str
    local: ReachRun
    optimum: Optimum
    playback: ReachRun
    local_cost: float
    global_cost: float
    local_cost_estimates: dict[str, float]
    local_knots_q_rad: np.ndarray
    dense_path_error_max_m: float
    local_fit_path_error_m: float = float("nan")
    local_fit_start_offset_rad: float = float("nan")

    def entry(self) -> dict[str, Any]:
        """The criterion's entry of optimal.json."""
        o, pb = self.optimum, self.playback.summary
        diff = np.abs(self.local_knots_q_rad - o.q_rad)
        return {
            "local_run": LOCAL_RUN[self.criterion], "cost": CRITERIA[self.criterion],
            "local_cost": self.local_cost, "global_cost": self.global_cost,
            "local_cost_estimator": LOCAL_ESTIMATOR, "local_cost_estimates": self.local_cost_estimates,
            "ratio_by_estimator": {k: self.global_cost / v if v else float("nan")
                                   for k, v in self.local_cost_estimates.items()},
            "ratio": self.global_cost / self.local_cost if self.local_cost else float("nan"),
            "global_not_above_local": self.global_cost <= self.local_cost,
            "local_fit": {"knots_path_error_m": self.local_fit_path_error_m,
                          "start_q_offset_rad": self.local_fit_start_offset_rad,
                          "feasible_within_tolerance": bool(self.local_fit_path_error_m <= PATH_TOLERANCE_M)},
            "path_error_max_m": max(self.dense_path_error_max_m, o.node_path_error_max_m),
            "path_error_m": {"knots": o.node_path_error_max_m, "dense": self.dense_path_error_max_m,
                             "dense_points_per_interval": DENSE_POINTS_PER_INTERVAL, "tolerance_m": PATH_TOLERANCE_M,
                             "within_tolerance": bool(self.dense_path_error_max_m <= PATH_TOLERANCE_M)},
            "playback_path_error_max_m": pb["max_tip_error_m"],
            "q_final_rad": o.q_rad[-1].tolist(), "qd_final_rad_s": o.qd_rad_s[-1].tolist(),
            "qd_final_norm_rad_s": float(np.linalg.norm(o.qd_rad_s[-1])),
            "local_qd_final_norm_rad_s": float(np.linalg.norm(self.local.trace.qd_rad_s[-1])),
            "local_q_final_rad": self.local.summary["q_final_rad"], "playback_q_final_rad": pb["q_final_rad"],
            "max_abs_q_local_minus_global_rad": diff.max(axis=0).tolist(),
            "energy_balance": pb["energy_balance"], "local_energy_balance": self.local.summary["energy_balance"],
            "playback": {k: pb[k] for k in ("rms_tip_error_m", "peak_voltage_v", "peak_current_a",
                                            "electrical_energy_j", "saturated_steps", "diverged")},
            "playback_gains": local_feedback(self.local.provenance["controller_options"]),
            "solver": {"status": o.status, "iterations": o.iterations, "wall_s": o.wall_s, "objective": o.objective},
        }


def check_criteria(names: Sequence[str]) -> list[str]:
    """The criteria asked for, in :data:`CRITERIA`'s order, without repeats.

    Raises:
        UsageError: On an unknown or empty list.
    """
    unknown = [n for n in names if n not in CRITERIA]
    if unknown or not names:
        raise UsageError(f"unknown criteria {unknown}; choose from {list(CRITERIA)}")
    return [n for n in CRITERIA if n in names]


def dense_path_error_m(robot: controllers.Robot, optimum: Optimum, reach: HumanLikeReach,
                       per_interval: int = DENSE_POINTS_PER_INTERVAL) -> float:
    """Largest |tip(q(t)) - x_ref(t)| [m] of the optimum's spline at ``per_interval`` evenly spaced points of
    every interval (its knots included), the tip from MuJoCo's own kinematics (not the symbolic model).
    The transcription holds eq 90 at the knots only: a C^2 cubic spline of n joints has n free numbers per
    interval, too few to hold the tip's 3 coordinates at more than one point of it for n = 4."""
    knots = optimum.time_s
    fractions = np.arange(per_interval) / per_interval
    times = np.append((knots[:-1, None] + fractions * np.diff(knots)[:, None]).ravel(), knots[-1])
    return path_error_m(robot, optimum.spline()(times)[0], reach(times)[0])


def path_error_m(robot: controllers.Robot, q_rad: np.ndarray, x_ref_m: np.ndarray) -> float:
    """Largest |tip(q_k) - x_ref_k| [m] over the rows of ``q_rad`` ``(P, n)`` and ``x_ref_m`` ``(P, 3)``, the tip
    from MuJoCo's kinematics."""
    data, worst = mujoco.MjData(robot.model), 0.0
    for qi, xi in zip(q_rad, x_ref_m):
        data.qpos[robot.qpos_index] = qi
        mujoco.mj_kinematics(robot.model, data)
        worst = max(worst, float(np.linalg.norm(data.site_xpos[robot.site_id] - xi)))
    return worst


def local_feedback(options: dict[str, Any]) -> dict[str, float]:
    """The feedback gains that act in a local run, from its controller's options, as playback gains.

    Every local criterion's joint position reference is the measured q, so k_q acts on nothing there (0);
    the velocity-level criteria (those with k_x) track their qd_r with k_v and use k_d = k_x; the
    acceleration-level ones (k_p, k_d) have no joint feedback (k_v = 0)."""
    if "kx" in options:
        return {"kq": 0.0, "kv": float(options["kv"]), "kx": float(options["kx"]), "kd": float(options["kx"]),
                "kp": 0.0}
    return {"kq": 0.0, "kv": 0.0, "kx": 0.0, "kd": float(options.get("kd", 0.0)), "kp": float(options.get("kp", 0.0))}


def cost_weights(robot: controllers.Robot) -> dict[str, np.ndarray]:
    """W of the velocity and acceleration criteria, W_e and w of eq 64, as the local criteria build them."""
    synergy = controllers.make("velocity", robot, **controller_options("velocity")[0])
    accel = controllers.make("acceleration", robot, **controller_options("acceleration")[0])
    energy = controllers.make("energy", robot, **controller_options("energy")[0])
    if not np.array_equal(synergy.weight, accel.weight):
        raise UsageError("the velocity and acceleration criteria use different W; one W is assumed")
    return {"weight": synergy.weight, "energy_weight": energy.weight, "w": energy.w}


def spline_samples(spline: JointSpline, times_s: np.ndarray) -> list[np.ndarray]:
    """q, qd, qdd, qddd of ``spline`` at ``times_s``, ``(n, P)`` each, for :func:`cost_of`."""
    return [v.T for v in (*spline(times_s), spline.jerk_rad_s3(times_s))]


def cost_of(criterion: str, arm: SymbolicArm, samples, weights_s: np.ndarray, weights: dict) -> float:
    """:func:`~.costs.path_cost` of numeric samples (q, qd, qdd, qddd), ``(n, P)`` each, as a float."""
    ca = require_casadi()
    return float(path_cost(criterion, arm, weights_s, *(ca.DM(v) for v in samples), **weights))


class _Setting:
    """What every criterion of one comparison shares: the arm, its symbolic model, the reach, the grid."""

    def __init__(self, robot: controllers.Robot, reach: HumanLikeReach, intervals: int, settings: SolverSettings,
                 points: dict, end: str) -> None:
        self.robot, self.reach, self.intervals, self.settings, self.points = robot, reach, intervals, settings, points
        self.end = end
        self.arm, self.weights = SymbolicArm(robot), cost_weights(robot)
        self.q0 = np.array(start_angles(robot, reach.start_m))
        duration = float(reach.duration_s)
        self.grid, (self.times, self.c) = np.linspace(0.0, duration, intervals + 1), gauss_points(intervals, duration)
        self.player_options: dict[str, Any] = {}

    def local_costs(self, name: str, local: ReachRun) -> tuple[dict[str, float], JointSpline]:
        """``name``'s cost of the local run by each estimator (:data:`LOCAL_ESTIMATORS`) and the fitted spline.

        ``spline_fit`` (the one compared): the log's q(t) fitted in least squares by the optimiser's own
        spline on its knots, then costed like the optimum; the others difference the log every 1 or 5 ms."""
        t, q = local.trace.time_s, local.trace.q_rad
        fitted = JointSpline.fit(self.grid, t, q)
        costs = {"spline_fit": cost_of(name, self.arm, spline_samples(fitted, self.times), self.c, self.weights)}
        for label, step in (("difference_1ms", 1), ("difference_5ms", 5)):
            sub = np.r_[np.arange(0, t.size - 1, step), t.size - 1]  # every step-th sample and the last
            costs[label] = cost_of(name, self.arm, samples_of_trace(t[sub], q[sub], self.times), self.c, self.weights)
        return costs, fitted

    def compare(self, name: str, local: ReachRun, mcap_dir: Path | None, record_options: dict | None) -> Comparison:
        """Cost ``local`` under ``name``, solve from its path, cost the optimum, play it back."""
        estimates, fitted = self.local_costs(name, local)
        knots = (fitted.q_rad.T, fitted.qd_rad_s.T, fitted.qdd_rad_s2.T)
        optimum = solve_whole_reach(name, self.robot, self.arm, self.reach, self.q0, intervals=self.intervals,
                                    guess=knots, settings=self.settings, end=self.end, **self.weights)
        spline = optimum.spline()
        global_cost = cost_of(name, self.arm, spline_samples(spline, self.times), self.c, self.weights)
        gains = local_feedback(local.provenance["controller_options"])
        player = PlaybackController(self.robot, trajectory=spline, **gains,
                                    source=f"arm4dof optimal: whole-reach {name} optimum, N = {self.intervals}")
        mcap = None if mcap_dir is None else Path(mcap_dir) / f"optimal_{name}.mcap"
        playback = run_reach(f"optimal_{name}", controller=player, mcap_path=mcap, record_options=record_options,
                             duration_s=float(self.reach.duration_s), **self.points)
        self.player_options[name] = {k: v for k, v in player.options().items() if k not in ("trajectory", "source")}
        # the local fit is where the local cost is read: how far it is from a feasible point of this problem
        fit_error = path_error_m(self.robot, fitted.q_rad, self.reach(self.grid)[0])
        fit_offset = float(np.abs(fitted.q_rad[0] - self.q0).max())
        return Comparison(name, local, optimum, playback, estimates[LOCAL_ESTIMATOR], global_cost, estimates, knots[0].T,
                          dense_path_error_m(self.robot, optimum, self.reach), fit_error, fit_offset)


def compare_criteria(names: Sequence[str], *, intervals: int = 100, reach: HumanLikeReach | None = None,
                     settings: SolverSettings = SolverSettings(), end: str = "free", mcap_dir: Path | None = None,
                     record_options: dict | None = None,
                     progress: Callable[[str], None] | None = None) -> tuple[list[Comparison], dict[str, Any]]:
    """Solve and play back every criterion of ``names`` on ``reach`` (one eq 90 reach at rest_blend 0;
    default the paper's, T = 1 s); return the comparisons and the record of every option that shaped them.

    Raises:
        UsageError: On an unknown criterion, or a reach with a blend or a batch.
    """
    ca = require_casadi()
    names, reach = check_criteria(names), reach or HumanLikeReach()
    if end not in END_RULES:
        raise UsageError(f"end must be one of {END_RULES}, got {end!r}")
    if reach.rest_blend or np.ndim(reach.duration_s) or np.ndim(reach.start_m) != 1 or np.ndim(reach.end_m) != 1:
        raise UsageError("the whole-reach problem takes one reach of eq 90 (no batch, no rest blend)")
    robot = controllers.Robot(load_model())
    check_problem(robot, reach, intervals)  # before the local runs: a bad N, T or reach costs nothing
    duration = float(reach.duration_s)
    points = {k: np.asarray(getattr(reach, k), dtype=float).tolist() for k in ("start_m", "end_m", "bump_m")}
    setting = _Setting(robot, reach, intervals, settings, points, end)
    locals_: dict[str, ReachRun] = {}
    out = []
    for name in names:
        local_name = LOCAL_RUN[name]
        if local_name not in locals_:
            locals_[local_name] = run_reach(local_name, duration_s=duration, **points)
        out.append(setting.compare(name, locals_[local_name], mcap_dir, record_options))
        if progress:
            progress(name)
    reach_record = {"equation": "eq 90-91", "duration_s": duration, **points}
    record = _record(names, intervals, reach_record, settings, setting.weights, locals_, setting.player_options, ca)
    record["end_rule"] = {"free": "qd(T), qdd(T) free (the tip at rest on eq 90, the joints may still move)",
                          "rest": "qd(T) = 0 (the joints at rest at T; qdd(T) free, because qdd(T) = 0 too "
                                  "is infeasible with eq 90 at every knot, see problem.END_RULES)"}[end]
    return out, record


def _run_settings(provenance: dict[str, Any]) -> dict[str, Any]:
    """What a paper run is compared on (:func:`~.report.paper_differences`): the S of the synergy criteria, T,
    the horizon [s], the start rule and the feedback of the local runs (``provenance``: one of theirs)."""
    return {"weights": controller_options("velocity")[1], "duration_s": provenance["duration_s"],
            "horizon_s": provenance["horizon_s"], "start": provenance["start"], "feedback": provenance["feedback"]}


def _record(names, intervals, reach, settings, weights, locals_, player_options, ca) -> dict[str, Any]:
    """The options block of optimal.json: solver, grid, scheme, start rule, weights, the local runs' options."""
    return {
        "criteria": list(names), "reach": reach,
        "solver": f"IPOPT through CasADi {ca.__version__} (Opti), exact Hessian",
        "tolerances": {"tol": settings.tol, "constr_viol_tol": settings.constr_viol_tol, "max_iter": settings.max_iter,
                       "max_wall_time_s": settings.max_wall_time_s, "acceptable_tol": settings.acceptable_tol,
                       "acceptable_constr_viol_tol": settings.acceptable_constr_viol_tol,
                       "acceptable_iter": settings.acceptable_iter, "linear_solver": "MUMPS (IPOPT's default)"},
        "intervals": intervals, "dt_s": reach["duration_s"] / intervals,
        "scheme": "direct transcription: knots q, qd, qdd of a C2 piecewise-cubic joint path (constant jerk per "
                  "interval, its kinematics exact); tau (eq 2) at 3 Gauss-Legendre points per interval as "
                  "constrained variables, dtau/dt from the quadratic through them",
        "quadrature": "3-point Gauss-Legendre per interval (exact for the velocity, acceleration and jerk costs "
                      "of a piecewise cubic)",
        "path_constraint": "tip(q_k) = x_ref(t_k) at every knot; between knots the spline's distance from eq 90 is "
                           f"measured at {DENSE_POINTS_PER_INTERVAL} points per interval and flagged above "
                           f"{PATH_TOLERANCE_M:g} m",
        "start_rule": "q(0) = the local runs' q0 (IK of x_ref(0)); qd(0) free subject to J(q0) qd(0) = xd_ref(0)",
        "motor_limits": "|tau| <= N K i_max; u = (R tau + L dtau/dt) / (N K) + K N qd in ctrlrange at every "
                        "quadrature point (inductance kept; dtau/dt from the quadratic through the interval's "
                        "three torques)",
        "W": weights["weight"], "energy_W": weights["energy_weight"], "energy_w": weights["w"], "kappa": 0.0,
        "initial_guess": "the local run's q(t) fitted by the spline on the grid (spline_fit)",
        "local_cost_of_a_run": "spline_fit: the local run's logged q(t) fitted in least squares by the same C2 "
                               "cubic spline on the same knots, then the same cost function and quadrature as the "
                               "optimum; also recorded (local_cost_estimates): difference_1ms / difference_5ms, "
                               "the 1 kHz log (or every 5th sample) differenced three times by central "
                               "differences and interpolated linearly to the quadrature points",
        "local_runs": {n: r.provenance["controller_options"] for n, r in locals_.items()},
        "local_run_settings": _run_settings(next(iter(locals_.values())).provenance),
        "playback": {"controller": "playback (controllers/playback.py): eq 53 on the optimum's spline with the "
                                   "feedback gains that act in the cost's local run (compare.local_feedback)",
                     "options": player_options,
                     "start": "q0 as the local runs, qd0 = the optimum's qd(-h/2) = qd(0) - (h/2) qdd(0)"},
    }
