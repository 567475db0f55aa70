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

from arm4dof import controllers
from arm4dof.controllers import controller_options
from arm4dof.assets import load_model
from arm4dof.errors import UsageError
from arm4dof.envs.core import START_RULE, DataStepper, MetricsSink, ReachTask, Rollout, Trace, TraceSink
from arm4dof.envs.core.rollout import Sink
from arm4dof.envs.logs.provenance import provenance

__all__ = ["ReachRun", "run_reach", "controller_options", "check_memory", "TRACE_BYTES_PER_SAMPLE"]


@dataclass
class ReachRun:
    """A finished run: its trace (samples k = 0..K), its summary (the metrics) and its provenance
    record (:func:`~arm4dof.envs.logs.provenance.provenance`, also the MCAP log's metadata)."""

    trace: Trace
    summary: dict[str, Any]
    provenance: dict[str, Any]

    @property
    def q_final_rad(self) -> list[float]:
        """q at the end of the run [rad]."""
        return self.summary["q_final_rad"]


#: Peak memory per sample of a run [bytes]: the trace keeps every sample as small arrays and
#: copies them into whole arrays at the end. Measured: 2.4 kB of peak RSS per sample over a
#: 20 000-sample run (CPython 3.11, numpy 2); rounded up.
TRACE_BYTES_PER_SAMPLE = 2500


def available_memory_bytes() -> int | None:
    """Memory this process may still take [bytes]: ``MemAvailable`` of ``/proc/meminfo``, capped
    by a cgroup v2 ``memory.max``; None where neither can be read."""
    found = []
    try:
        with open("/proc/meminfo") as fh:
            found += [int(line.split()[1]) * 1024 for line in fh if line.startswith("MemAvailable:")]
    except (OSError, ValueError, IndexError):
        pass
    try:
        with open("/sys/fs/cgroup/memory.max") as fh, open("/sys/fs/cgroup/memory.current") as cur:
            found.append(int(fh.read()) - int(cur.read()))
    except (OSError, ValueError):  # no cgroup v2, or "max"
        pass
    return min(found) if found else None


def check_memory(n_samples: int, duration_s: float) -> None:
    """Refuse, before simulating, a run whose trace would not fit in the memory available.

    Raises:
        UsageError: With the estimate, naming the duration.
    """
    need, free = n_samples * TRACE_BYTES_PER_SAMPLE, available_memory_bytes()
    if free is not None and need > free:
        raise UsageError(f"a run of {duration_s:g} s keeps {n_samples} samples in memory, about "
                         f"{need / 2**30:.1f} GiB ({TRACE_BYTES_PER_SAMPLE} bytes each), but only "
                         f"{free / 2**30:.1f} GiB is available: choose a shorter duration")


def run_reach(name: str, *, weights: str | None = None, duration_s: float = 1.0, horizon_s: float | None = None,
              model_file: Path | None = None, mcap_path: Path | None = None,
              record_options: dict[str, Any] | None = None, sinks: Sequence[Sink] = ()) -> ReachRun:
    """Simulate the paper's reach closed loop in MuJoCo with the DC motors and summarise it.

    Args:
        name: Controller name (see ``controllers.CONTROLLERS``).
        weights: ``"model"`` or ``"paper"`` for the synergy criteria; ``None`` for the default.
        duration_s: Duration T of the reach [s].
        horizon_s: Simulated time [s]; default T (a shorter horizon truncates the same reach).
        model_file: MJCF file; default the shipped arm.
        mcap_path: Also log the run to this MCAP file.
        record_options: Keyword options of :class:`~arm4dof.envs.logs.recorder.Recorder`.
        sinks: Further sinks of the rollout.

    Raises:
        UsageError: Before simulating, if the run's trace would not fit in memory
            (:func:`check_memory`), or on a bad duration.
    """
    model = load_model(model_file)
    options, weight_name = controller_options(name, weights)
    robot = controllers.Robot(model)
    ctrl = controllers.make(name, robot, **options)
    task = ReachTask(timestep_s=model.opt.timestep, duration_s=duration_s, horizon_s=horizon_s)
    check_memory(int(task.n_steps[0]) + 1, task.n_steps[0] * task.timestep_s)  # before any file is opened
    metrics, trace = MetricsSink.for_task(task, robot), TraceSink(robot, label=name)
    rollout = Rollout(DataStepper(model, robot), task, ctrl, sinks=[metrics, trace, *sinks])
    record = provenance(model, controller=name, options=ctrl.options(), start_rule=START_RULE, seed=None,
                        weights=weight_name, duration_s=float(duration_s),
                        horizon_s=float(task.n_steps[0] * task.timestep_s),
                        model_file=str(model_file or "assets/arm4dof.xml"))
    start = time.perf_counter()
    if mcap_path is None:
        rollout.run()
    else:
        _run_recorded(rollout, mcap_path, name=name, record=record, record_options=record_options or {})
    summary = {"controller": name, "weights": weight_name, "duration_s": float(duration_s),
               **metrics.metrics()[0], "wall_time_s": time.perf_counter() - start}
    return ReachRun(trace=trace.trace(), summary=summary, provenance=record)


def _run_recorded(rollout: Rollout, path: Path, *, name: str, record: dict[str, Any],
                  record_options: dict[str, Any]) -> None:
    """Run ``rollout`` with the MCAP recorder as one more sink; the file is closed whatever happens."""
    from arm4dof.envs.logs.provenance import mcap_metadata
    from arm4dof.envs.logs.recorder import Recorder
    from arm4dof.envs.logs.sink import McapSink

    model = rollout.robot.model
    with Recorder(path, model, metadata=mcap_metadata(record), controller=name, **record_options) as recorder:
        rollout.sinks.append(McapSink(recorder))
        try:
            rollout.run()
        finally:
            rollout.sinks.pop()
