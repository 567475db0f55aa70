"""One closed-loop run of the reach (eqs 90-91) with a named controller: ``arm4dof run`` and ``paper``.

It composes the core and holds no loop or metric of its own: a
:class:`~arm4dof.envs.core.rollout.Rollout` on one ``MjData`` with the metrics sink, a
trace for plots and video, and, when asked, the MCAP recorder as one more sink.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike

from arm4dof import controllers
from arm4dof.controllers import controller_options
from arm4dof.assets.build import ModelSource
from arm4dof.errors import UsageError
from arm4dof.envs.core import START_RULES, DataStepper, MetricsSink, ReachTask, Rollout, Trace, TraceSink
from arm4dof.envs.core.memory import require_memory
from arm4dof.envs.core.model_reach import model_reach, require_reachable
from arm4dof.envs.core.rollout import Sink
from arm4dof.envs.core.task import run_length_problem, start_rule_text, whole_steps
from arm4dof.envs.logs.provenance import provenance

__all__ = ["ReachRun", "run_reach", "controller_options", "check_memory", "reach_task", "TRACE_BYTES_PER_SAMPLE",
           "FEEDBACK_MODES", "check_timestep", "check_whole_steps"]

#: ``feedback`` of a run: every gain as the criterion has it, or every :data:`~arm4dof.controllers.FEEDBACK_GAINS` at 0.
FEEDBACK_MODES = ("on", "off")


@dataclass
class ReachRun:
    """A finished run: its trace (samples k = 0..K; None when the run was asked to keep none), its summary
    (the metrics) and its provenance record (:func:`~arm4dof.envs.logs.provenance.provenance`, also the MCAP
    log's metadata)."""

    trace: Trace | None
    summary: dict[str, Any]
    provenance: dict[str, Any]

    @property
    def q_final_rad(self) -> list[float]:
        """q at the end of the run [rad]."""
        return self.summary["q_final_rad"]


#: Bound on a run's memory per sample [bytes], what :func:`check_memory` refuses by: the trace
#: holds a row of every field per sample (244 bytes for the 4-DOF arm, 367 for a 7-DOF one), twice
#: at the end (the sink's arrays and the copy :meth:`~arm4dof.envs.core.TraceSink.trace` returns).
#: The bound is generous; tests/test_outputs.py checks it against a real run's peak.
TRACE_BYTES_PER_SAMPLE = 2500


#: Largest physics step [s]: well above the motors' L/R (0.28 ms) already, and Euler's energy
#: residual grows with h (docs: README "Energy balance"); a coarser h is a setting error.
MAX_TIMESTEP_S = 0.01


def check_timestep(timestep_s: float, span_s: float) -> None:
    """Refuse a chosen step that is not in (0, :data:`MAX_TIMESTEP_S`] or does not divide the run's span
    ``span_s`` [s] into whole steps (:func:`check_whole_steps`).

    Raises:
        UsageError: Naming the step and the span.
    """
    if not (np.isfinite(timestep_s) and 0 < timestep_s <= MAX_TIMESTEP_S):
        raise UsageError(f"timestep_s must be in (0, {MAX_TIMESTEP_S}] s, got {timestep_s:g}")
    check_whole_steps(timestep_s, span_s)


def check_whole_steps(timestep_s: float, span_s: float, *, span_name: str = "the run length (duration_s or horizon_s)",
                      fixed_step: bool = False) -> None:
    """Refuse a span ``span_s`` [s] that no run can simulate at the step h = ``timestep_s`` [s], chosen or the
    model's own: one not finite, shorter than h or longer than ``MAX_STEPS`` of them
    (:func:`~arm4dof.envs.core.task.run_length_problem`), or not a whole number of steps (the run would end at
    round(T / h) h, not at T, and its log miss t = T). ``span_name`` names the span in the message; with
    ``fixed_step`` (h is not an option of the caller) the fix offered is a span only.

    Raises:
        UsageError: Naming the span and the step, with a span (and, unless ``fixed_step``, a step) that would fit.
    """
    problem = run_length_problem(span_name, span_s, timestep_s)
    if problem is not None:
        raise UsageError(problem)
    steps = span_s / timestep_s
    if not whole_steps(span_s, timestep_s):
        fit = max(1, round(steps))
        if fixed_step:
            raise UsageError(f"{span_name} = {span_s:g} s is not a whole number of the model's timesteps h = "
                             f"{timestep_s:g} s ({steps:.4f}): give {span_name} {fit * timestep_s:g} s, say")
        raise UsageError(f"timestep_s = {timestep_s:g} s does not divide the run's {span_s:g} s into whole steps "
                         f"({steps:.4f}); choose h = {span_s / fit:g} s, say, or a span of {fit * timestep_s:g} s")


def check_memory(n_samples: int, duration_s: float) -> None:
    """Refuse, before simulating, a run whose trace would not fit in the memory available
    (:func:`~arm4dof.envs.core.memory.require_memory`).

    Raises:
        UsageError: With the estimate, naming the duration.
    """
    require_memory(n_samples * TRACE_BYTES_PER_SAMPLE, f"the {n_samples} samples that a run of {duration_s:g} s keeps "
                   f"in memory, at {TRACE_BYTES_PER_SAMPLE} bytes each,", "choose a shorter duration")


def reach_task(start: str, *, n_joints: int, timestep_s: float, duration_s: float,
               horizon_s: float | None = None, reach: dict[str, Any] | None = None) -> ReachTask:
    """A reach under start rule ``start`` (a key of :data:`~arm4dof.envs.core.START_RULES`):
    ``consistent`` is eq 90 from the criterion's own start velocity, ``rest`` the blended reach
    (``rest_blend`` = :data:`~arm4dof.envs.core.task.REST_BLEND`) from qd0 = 0. ``reach`` holds the
    :class:`ReachTask` keywords of :func:`~arm4dof.envs.core.model_reach.model_reach` (start, end, bump,
    q0; its duration is ``duration_s``); default the paper's reach.

    Raises:
        UsageError: On an unknown start rule.
    """
    from arm4dof.envs.core.task import REST_BLEND

    if start not in START_RULES:
        raise UsageError(f"start must be one of {sorted(START_RULES)}, got {start!r}")
    rest = start == "rest"
    where = {k: v for k, v in (reach or {}).items() if k != "duration_s"}
    return ReachTask(timestep_s=timestep_s, duration_s=duration_s, horizon_s=horizon_s, **where,
                     rest_blend=REST_BLEND if rest else 0.0, qd0_rad_s=np.zeros(n_joints) if rest else None)


def _robot_and_controller(name: str, source: ModelSource, controller: controllers.Controller | None, *,
                          weights: str | None, feedback: str, timestep_s: float | None, model_file: Path | None,
                          span_s: float):
    """The arm and the criterion of a run: built from ``source`` (at ``timestep_s``, checked against the simulated
    span [s], before the robot reads it), or a ``controller`` built beforehand (it runs on its own robot's model,
    so a timestep or model file would be ignored: refused)."""
    if controller is None:
        model, site = source.build()
        if timestep_s is not None:
            check_timestep(timestep_s, span_s)
            model.opt.timestep = float(timestep_s)
        robot = controllers.Robot(model, site=site)
        check_whole_steps(robot.timestep_s, span_s)  # the model's own h too, not only a chosen one
        return (robot, *_controller(name, robot, weights, feedback))
    if timestep_s is not None or model_file is not None:
        raise UsageError("a built controller runs on its own robot's model: give no timestep_s or model_file")
    check_whole_steps(controller.robot.timestep_s, span_s)
    return controller.robot, controller, "none"


def _controller(name: str, robot: controllers.Robot, weights: str | None, feedback: str):
    """The criterion ``name`` with its default options and ``feedback`` (a :data:`FEEDBACK_MODES`), and the
    name of its weights."""
    if feedback not in FEEDBACK_MODES:
        raise UsageError(f"feedback must be one of {list(FEEDBACK_MODES)}, got {feedback!r}")
    options, weight_name = controller_options(name, weights)
    ctrl = controllers.make(name, robot, **options)
    return (ctrl if feedback == "on" else controllers.without_feedback(ctrl)), weight_name


def run_reach(name: str, *, weights: str | None = None, duration_s: float = 1.0, horizon_s: float | None = None,
              model_file: Path | None = None, mcap_path: Path | None = None,
              record_options: dict[str, Any] | None = None, sinks: Sequence[Sink] = (),
              timestep_s: float | None = None, feedback: str = "on", start: str = "consistent",
              source: ModelSource | None = None, start_m: ArrayLike | None = None, end_m: ArrayLike | None = None,
              bump_m: ArrayLike | None = None, controller: controllers.Controller | None = None,
              keep_trace: bool = True) -> ReachRun:
    """Simulate a reach (the paper's, unless the model or the points say otherwise) closed loop in MuJoCo
    with the DC motors and summarise it.

    Args:
        name: Controller name (see ``controllers.CONTROLLERS``).
        weights: ``"model"`` or ``"paper"`` for the synergy criteria; ``None`` for the default.
        duration_s: Duration T of the reach [s].
        horizon_s: Simulated time [s]; default T (a shorter horizon truncates the same reach).
        model_file: MJCF file; default the shipped arm (``source.path`` if ``source`` is given).
        source: The model, its site, a motor datasheet to attach and its joint ranges
            (:class:`~arm4dof.assets.build.ModelSource`); default ``model_file`` as it is.
        start_m, end_m, bump_m: x0, xk and b of eq 90 [m]; default the model's reach
            (:func:`~arm4dof.envs.core.model_reach.model_reach`: the paper's eq 90, else 0.2 m from the keyframe).
        mcap_path: Also log the run to this MCAP file.
        record_options: Keyword options of :class:`~arm4dof.envs.logs.recorder.Recorder`.
        sinks: Further sinks of the rollout.
        timestep_s: The model's ``opt.timestep`` h [s]; default the model's (1 ms). The reach is sampled
            at every step of the new h (K = round(T / h)), and the motors' step response follows h.
        feedback: ``"on"``, or ``"off"``: every feedback gain of the criterion at 0 (:data:`FEEDBACK_MODES`).
        start: The start rule, ``"consistent"`` (default) or ``"rest"`` (:func:`reach_task`).
        controller: A controller built on a robot of this model, run instead of ``name``'s (which then only
            labels the run; its weights are recorded as ``"none"``); ``feedback`` and ``weights`` do not apply.
        keep_trace: Keep the samples (``ReachRun.trace``); False: only the summary (a study's row).

    Raises:
        UsageError: Before simulating, if the run's trace would not fit in memory
            (:func:`check_memory`), or on a bad duration, timestep, feedback or start rule; an end point
            out of reach (``UnreachableTargetError``).
        ModelFileError, ModelError, ConfigFileError: On a model the criteria cannot drive or a bad datasheet.
    """
    source = source or ModelSource(path=model_file)
    robot, ctrl, weight_name = _robot_and_controller(name, source, controller, weights=weights, feedback=feedback,
                                                     timestep_s=timestep_s, model_file=model_file,
                                                     span_s=duration_s if horizon_s is None else horizon_s)
    model, site = robot.model, robot.site_name
    reach = model_reach(robot, paper=source.paper, start_m=start_m, end_m=end_m, duration_s=duration_s, bump_m=bump_m)
    require_reachable(robot, reach["end_m"])
    task = reach_task(start, n_joints=robot.nv, timestep_s=model.opt.timestep, duration_s=duration_s,
                      horizon_s=horizon_s, reach=reach)
    check_memory(int(task.n_steps[0]) + 1, task.n_steps[0] * task.timestep_s)  # before any file is opened
    task.start_q(robot, np.zeros(1, dtype=np.int64))  # so is an unreachable start (its IK is remembered for the run)
    metrics = MetricsSink.for_task(task, robot)
    trace = TraceSink(robot, n_steps=int(task.n_steps[0]), label=name) if keep_trace else None
    kept = [] if trace is None else [trace]
    rollout = Rollout(DataStepper(model, robot), task, ctrl, sinks=[metrics, *kept, *sinks])
    rule = start_rule_text(start, rollout.noise)  # the rule with its noise's values (none here: 0)
    record = provenance(model, controller=name, options=ctrl.options(), start_rule=rule, seed=None,
                        weights=weight_name, duration_s=float(duration_s), start=start, feedback=feedback,
                        horizon_s=float(task.n_steps[0] * task.timestep_s), controller_W=ctrl.record().get("W"),
                        **source.record(site), reach=_reach_record(reach))
    began = time.perf_counter()
    if mcap_path is None:
        rollout.run()
    else:
        _run_recorded(rollout, mcap_path, name=name, record=record, record_options=record_options or {})
    summary = {"controller": name, "weights": weight_name, "duration_s": float(duration_s),
               "timestep_s": float(model.opt.timestep), "start": start, "start_rule": rule,
               "feedback": feedback, **metrics.metrics()[0], "wall_time_s": time.perf_counter() - began}
    if source != ModelSource(path=source.path) or not source.paper or any(v is not None for v in (start_m, end_m, bump_m)):
        summary.update(source.record(site), reach=_reach_record(reach))
    return ReachRun(trace=None if trace is None else trace.trace(), summary=summary, provenance=record)


def _reach_record(reach: dict[str, Any]) -> dict[str, Any]:
    """The reach's x0, xk, b [m], T [s] and q0 [rad] (None: by the start rule) as JSON-able entries."""
    q0 = reach.get("q0_rad")
    return {"start_m": list(reach["start_m"]), "end_m": list(reach["end_m"]), "bump_m": list(reach["bump_m"]),
            "duration_s": reach["duration_s"], "q0_rad": None if q0 is None else np.asarray(q0).tolist()}


def _run_recorded(rollout: Rollout, path: Path, *, name: str, record: dict[str, Any],
                  record_options: dict[str, Any]) -> None:
    """Run ``rollout`` with the MCAP recorder as one more sink; the file is closed whatever happens."""
    from arm4dof.envs.logs.provenance import mcap_metadata
    from arm4dof.envs.logs.recorder import Recorder
    from arm4dof.envs.logs.sink import McapSink

    model = rollout.robot.model
    with Recorder(path, model, metadata=mcap_metadata(record), controller=name, site=rollout.robot.site_name,
                  **record_options) as recorder:
        record["images"] = recorder.image_settings  # as in the log's metadata: the record names what shaped it
        rollout.sinks.append(McapSink(recorder))
        try:
            rollout.run()
        finally:
            rollout.sinks.pop()
