"""Every criterion on a real 7-DOF arm, the Franka Emika Panda (``assets/panda.xml``), near its joint limits.

    arm4dof arm7 [--out DIR] [--json] [--horizon-s S] [--controllers A,B] [--reaches default,fold]
                 [--limit-gain-scale K]

Both reaches start at the model's first keyframe (the Panda's "home" pose) and move the flange along a
straight line in T = 1 s with eq 91's alpha(t) and no bump (eq 90 with b = 0), so x_ref starts and ends
at rest and every criterion starts from qd = 0 (:data:`REACHES`):

- ``default``: 0.2 m along (1, 1, -1)/sqrt(3), the reach a foreign model gets by default. Three task
  coordinates leave seven joints a four-dimensional null space; the torque criteria (eq 64) move the
  light wrist joints there, into their ranges.
- ``fold``: 0.3 m along (-1, 0, -1)/sqrt(2), towards the base: the elbow q4 folds towards its lower
  limit, so every solution runs close to it and the null space decides by how much.

Each criterion runs on the one closed loop (:func:`~arm4dof.envs.core.simulate.simulate`: the rollout on a
``DataStepper`` with the metrics and trace sinks) in each :data:`VARIANTS` of the joint-limit handling
of :mod:`arm4dof.controllers.limits`: neither the barrier nor the clamp (MuJoCo's limit constraint is
then the only stop), the clamp alone, the barrier alone, both. The barrier's gain is each criterion's
default ``limit_gain`` (1/s or 1/s^2 by the criterion's level) times one scale (``--limit-gain-scale``, default 1);
every option is recorded. Options that differ
from a criterion's defaults, and why, are in :func:`criterion_options`. Writing the table and the figure
lives in :mod:`arm4dof.experiments.arm7_report`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from arm4dof import controllers
from arm4dof.assets import load_model, model_path
from arm4dof.controllers.weights import model_s, synergy_weight
from arm4dof.envs.core import MetricsSink, ReachTask, Trace, simulate
from arm4dof.envs.core.model_reach import DEFAULT_REACH_DIRECTION, DEFAULT_REACH_M, model_reach, require_reachable
from arm4dof.envs.logs.provenance import provenance
from arm4dof.experiments import report
from arm4dof.experiments.paper import PAPER_CONTROLLERS

__all__ = ["PANDA_FILE", "PANDA_SITE", "PANDA_QD_MAX_RAD_S", "REACHES", "VARIANTS", "Arm7Run", "panda_robot",
           "panda_reach", "criterion_options", "run_one", "run_study", "study_summary"]

PANDA_FILE, PANDA_SITE = "panda.xml", "flange"
#: Franka's published joint velocity limits [rad/s] (the model file's header); MJCF has no field for them.
PANDA_QD_MAX_RAD_S = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
#: The reaches by name: unit direction, distance [m], duration T [s], bump b of eq 90 [m].
REACHES = {
    "default": {"direction": list(DEFAULT_REACH_DIRECTION), "distance_m": DEFAULT_REACH_M},
    "fold": {"direction": (np.array([-1.0, 0.0, -1.0]) / np.sqrt(2.0)).tolist(), "distance_m": 0.3},
}
for _reach in REACHES.values():
    _reach.update(duration_s=1.0, bump_m=[0.0, 0.0, 0.0], start="the model's first keyframe (home)")
#: The joint-limit handling of a run: ``limit_gain`` (None: the criterion's default) and ``limit_clamp``.
VARIANTS = {"none": {"limit_gain": 0.0, "limit_clamp": False}, "clamp": {"limit_gain": 0.0, "limit_clamp": True},
            "barrier": {"limit_gain": None, "limit_clamp": False}, "both": {"limit_gain": None, "limit_clamp": True}}
#: The extended Jacobian's synergy ratio: q6 - q6(0) = -RATIO (q4 - q4(0)), the paper's finger-like 2/3.
SYNERGY_RATIO = 2.0 / 3.0
START_RULE = "q0 = the model's first keyframe; qd0 = the criterion's start velocity (0: x_ref starts at rest)"


@dataclass
class Arm7Run:
    """One run: criterion, reach, limit variant, its trace, metrics and provenance record."""

    name: str
    reach: str
    variant: str
    trace: Trace
    metrics: dict[str, Any]
    provenance: dict[str, Any]
    limits: Any  # the robot's JointLimits

    def row(self) -> dict[str, Any]:
        """The table's row: tip error, the least margin to a limit and its joint, the joints that came within the
        barrier's margin (least distance below ``limit_margin`` times the half-range: d < d0), clamps, saturation,
        speed."""
        q, lim = self.trace.q_rad, self.limits
        per_joint = np.where(lim.limited, np.minimum(q - lim.low_rad, lim.high_rad - q), np.inf).min(axis=0)
        speed = np.abs(self.trace.qd_rad_s).max(axis=0) / PANDA_QD_MAX_RAD_S
        options = self.provenance["controller_options"]
        near = lim.limited & (per_joint < options["limit_margin"] * (lim.high_rad - lim.low_rad) / 2)
        return {"controller": self.name, "reach": self.reach, "variant": self.variant,
                "limit_gain": options["limit_gain"], "limit_clamp": options["limit_clamp"],
                "max_tip_error_m": self.metrics["max_tip_error_m"], "rms_tip_error_m": self.metrics["rms_tip_error_m"],
                "min_margin_rad": self.metrics["min_limit_margin_rad"],
                "min_margin_joint": f"q{int(np.argmin(per_joint)) + 1}", "min_margin_per_joint_rad": per_joint,
                "barrier_margin_joints": [f"q{j + 1}" for j in np.flatnonzero(near)],
                "clamped_steps": self.metrics["limit_clamped_steps"], "saturated_steps": self.metrics["saturated_steps"],
                "peak_speed_over_limit": float(speed.max()), "peak_speed_joint": f"q{int(np.argmax(speed)) + 1}",
                "diverged": self.metrics["diverged"]}


def panda_robot() -> controllers.Robot:
    """The shipped Panda with its task site ``flange``."""
    return controllers.Robot(load_model(model_path(PANDA_FILE)), site=PANDA_SITE)


def panda_reach(robot: controllers.Robot, reach: str, horizon_s: float | None = None) -> ReachTask:
    """Reach ``reach`` of :data:`REACHES` as a task (``horizon_s`` [s] truncates it): a foreign model's reach
    (:func:`~arm4dof.envs.core.model_reach.model_reach`, from the first keyframe) with the reach's end point.

    Raises:
        UnreachableTargetError: If the end point is out of the Panda's reach.
    """
    spec = REACHES[reach]
    start = np.asarray(model_reach(robot, paper=False)["start_m"])
    end = start + spec["distance_m"] * np.asarray(spec["direction"])
    require_reachable(robot, end)
    keywords = model_reach(robot, paper=False, end_m=end, duration_s=spec["duration_s"], bump_m=spec["bump_m"])
    return ReachTask(timestep_s=robot.model.opt.timestep, horizon_s=horizon_s, **keywords)


def criterion_options(name: str, robot: controllers.Robot, q0: NDArray) -> dict[str, Any]:
    """The options that differ from ``name``'s defaults on the Panda, and why:

    - velocity, acceleration: W = w w^T + S (eq 97), w = 1, S = diag M(q0) at the start pose, arm only (eq
      96's rule at the reach's q0; the default q0 = 0 lies outside q4's range);
    - extended_jacobian: l = n - 3 = 4 synergies of its own (the default on 7 joints holds the four joints the tip
      needs least at the home pose, :func:`~arm4dof.controllers.synergy_constraint.default_synergy`): the three
      twists q3, q5, q7 stay at their start values and q6 - q6(0) = -(2/3)(q4 - q4(0)).
    The others keep their defaults (geometric W = I; energy W = I, kappa = 0; energy_regularised kappa = 1).
    """
    if name in ("velocity", "acceleration"):
        return {"weights": synergy_weight(model_s(robot, q0), np.ones(robot.nv))}
    if name == "extended_jacobian":
        a = np.zeros((4, robot.nv))
        a[0, 2] = a[1, 4] = a[2, 6] = 1.0
        a[3, 5], a[3, 3] = 1.0, SYNERGY_RATIO
        return {"constraint": {"matrix": a, "offset": a @ q0}}
    return {}


def run_one(name: str, robot: controllers.Robot, *, reach: str = "default", variant: str = "both",
            horizon_s: float | None = None, gain_scale: float = 1.0) -> Arm7Run:
    """Criterion ``name`` on reach ``reach`` with the limit handling ``variant`` (:data:`VARIANTS`); a variant
    with the barrier uses ``gain_scale`` times the criterion's default ``limit_gain`` (a number without units)."""
    task = panda_reach(robot, reach, horizon_s)
    limits = dict(VARIANTS[variant])
    if limits["limit_gain"] is None:
        limits["limit_gain"] = float(gain_scale) * controllers.controller_class(name).LIMIT_GAIN
    options = {**criterion_options(name, robot, task.start_q(robot, np.arange(1))[0]), **limits}
    ctrl = controllers.make(name, robot, **options)
    metrics = MetricsSink.for_task(task, robot)
    trace = simulate(ctrl, task, sinks=[metrics], label=name)
    record = provenance(robot.model, controller=name, options=ctrl.options(), start_rule=START_RULE, seed=None,
                        model_file=f"assets/{PANDA_FILE}", site=PANDA_SITE, reach=reach, reach_spec=REACHES[reach],
                        limit_variant=variant, limit_gain_scale=float(gain_scale), horizon_s=float(task.n_steps[0] * task.timestep_s),
                        controller_W=ctrl.record().get("W"))
    return Arm7Run(name=name, reach=reach, variant=variant, trace=trace, metrics=metrics.metrics()[0],
                   provenance=record, limits=robot.limits)


def run_study(names: Sequence[str] = PAPER_CONTROLLERS, reaches: Sequence[str] = tuple(REACHES), *,
              horizon_s: float | None = None, gain_scale: float = 1.0,
              progress: Callable[[str], None] | None = None) -> list[Arm7Run]:
    """Every criterion of ``names`` on every reach of ``reaches`` in every variant of :data:`VARIANTS`, the
    barrier at ``gain_scale`` times each criterion's default gain."""
    robot, runs = panda_robot(), []
    for reach in reaches:
        for name in names:
            for variant in VARIANTS:
                runs.append(run_one(name, robot, reach=reach, variant=variant, horizon_s=horizon_s,
                                    gain_scale=gain_scale))
                if progress:
                    progress(f"{reach}: {name}, {variant}")
    return runs


def study_summary(runs: Sequence[Arm7Run], *, gain_scale: float = 1.0) -> dict[str, Any]:
    """The JSON-able record of the study: model, reaches, variants, the table's rows and each run's provenance
    (every option of its controller)."""
    first = runs[0]
    reaches = {}
    for r in runs:
        reaches.setdefault(r.reach, {**REACHES[r.reach], "start_m": r.trace.ref_m[0], "end_m": r.trace.ref_m[-1],
                                     "horizon_s": r.provenance["horizon_s"]})
    return report.jsonable({
        "model_file": f"assets/{PANDA_FILE}", "site": PANDA_SITE, "model_sha256": first.provenance["model_sha256"],
        "joint_range_rad": np.column_stack([first.limits.low_rad, first.limits.high_rad]),
        "velocity_limit_rad_s": PANDA_QD_MAX_RAD_S, "reaches": reaches, "variants": VARIANTS,
        "limit_gain_scale": float(gain_scale),
        "rows": [r.row() for r in runs],
        "runs": [{"controller": r.name, "reach": r.reach, "variant": r.variant, "provenance": r.provenance}
                 for r in runs],
    })
