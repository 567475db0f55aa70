"""What a run log holds, decoded in full: channels, message counts, duration, metadata and key metrics.

:func:`run_info` reads every message of a complete log (through
:func:`~arm4dof.envs.logs.mcap_io.decoded_messages`) and recomputes the run's metrics from the logged
samples with the run's own :class:`~arm4dof.envs.core.metrics.MetricsSink`, when the samples are
whole (one of each per-sample topic per ``/joint_states`` sample, no gap). A log that is not one run
of one model, or records a timestep that is not a number > 0, raises
:class:`~arm4dof.errors.McapFileError`.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from arm4dof.envs.logs.logged_trajectory import append_row, position_xyz
from arm4dof.envs.logs.mcap_io import decoded_messages, metadata_of
from arm4dof.errors import McapFileError

__all__ = ["run_info"]


def _contiguous(per_topic: dict[str, list], times_ns: list[int]) -> bool:
    """Every per-sample topic has one message per sample, and no sample is missing: no spacing
    exceeds 1.5 times the median (a recovered log that lost a chunk has a gap; metrics
    integrated across it would be wrong)."""
    n = len(per_topic["/tip"])
    same = all(len(per_topic[t]) == n for t in ("/tip/reference", "/motors", "/joint_states"))
    steps = np.diff(np.asarray(times_ns, dtype=np.int64))
    gap = len(steps) > 0 and bool(np.any(steps > 1.5 * np.median(steps)))
    return bool(n and same and len(per_topic["/controller"]) in (0, n) and not gap)


def _metrics(per_topic: dict[str, list], timestep_s: float) -> dict[str, Any]:
    """The run metrics of the logged samples, by the same sink as the run itself
    (:class:`~arm4dof.envs.core.metrics.MetricsSink`): K = samples - 1; ``diverged`` is not logged,
    and ``saturated_steps`` only where ``/controller`` was."""
    from arm4dof.envs.core.metrics import MetricsSink

    tip, ref = np.array(per_topic["/tip"]), np.array(per_topic["/tip/reference"])
    motors, q = np.array(per_topic["/motors"]), np.array(per_topic["/joint_states"])  # (K+1, n, [u, i, tau])
    n = len(tip)
    saturated = np.array(per_topic["/controller"], dtype=bool).reshape(n, -1) if per_topic["/controller"] \
        else np.zeros((n, motors.shape[1]), dtype=bool)
    sink = MetricsSink([n - 1], timestep_s, n_joints=q.shape[1], n_motors=motors.shape[1])
    voltage, current, torque = (np.ascontiguousarray(motors[..., j]) for j in range(3))
    for k in range(n):
        row = slice(k, k + 1)
        sink.add(np.array([k]), ref[row], tip[row], current[row], q[row], torque[row], voltage[row], saturated[row])
    out = sink.metrics()[0]
    del out["diverged"]
    if not per_topic["/controller"]:
        del out["saturated_steps"]
    return out


def run_info(path: str | Path) -> dict[str, Any]:
    """Channels, schemas, message counts, duration, metadata and key metrics, decoding every message.

    ``metrics`` is empty when a sample lacks a topic or samples are missing (e.g. a recovered
    log that lost a chunk).

    Raises:
        McapFileError: On a bad file.
    """
    counts: Counter[str] = Counter()
    channels: dict[str, dict[str, str]] = {}
    per_topic: dict[str, list] = {k: [] for k in ("/tip", "/tip/reference", "/motors", "/controller",
                                                  "/joint_states")}
    first = last = None
    backwards, sample_ns = 0, []
    for channel, message, msg in decoded_messages(path):
        counts[channel.topic] += 1
        channels.setdefault(channel.topic, {"schema": type(msg).DESCRIPTOR.full_name,
                                            "encoding": channel.message_encoding})
        backwards += last is not None and message.log_time < last
        first, last = first if first is not None else message.log_time, message.log_time
        _add_row(path, channel.topic, msg, message.log_time, per_topic, sample_ns)
    meta = metadata_of(path)
    timestep = _timestep(path, meta.get("arm4dof", {}))
    flags, motors = per_topic["/controller"], per_topic["/motors"]
    if flags and motors and len(flags[0]) != len(motors[0]):
        raise McapFileError(f"{path} has {len(flags[0])} /controller saturation flags per sample for "
                            f"{len(motors[0])} /motors: it is not one run of one model")
    metrics = _metrics(per_topic, timestep) if _contiguous(per_topic, sample_ns) else {}
    return {"file": str(path), "messages": sum(counts.values()), "counts": dict(counts), "channels": channels,
            "start_s": (first or 0) * 1e-9, "duration_s": ((last or 0) - (first or 0)) * 1e-9,
            "log_time_backwards": int(backwards), "metadata": meta, "metrics": metrics}


def _add_row(path: str | Path, topic: str, msg: Any, t_ns: int, per_topic: dict[str, list],
             sample_ns: list[int]) -> None:
    """Append what the metrics need of one decoded message of ``topic`` (log time ``t_ns`` [ns]) to
    ``per_topic[topic]``, and a ``/joint_states`` sample's time to ``sample_ns``; other topics are skipped.

    Raises:
        McapFileError: From :func:`~arm4dof.envs.logs.logged_trajectory.append_row`, on a sample of
            another size than its topic's first.
    """
    if topic in ("/tip", "/tip/reference"):
        per_topic[topic].append(position_xyz(msg))
    elif topic == "/motors":
        append_row(path, topic, per_topic["/motors"], [[m.voltage_v, m.current_a, m.torque_nm]
                                                       for m in msg.motors], t_ns)
    elif topic == "/controller":
        append_row(path, topic, per_topic["/controller"], list(msg.saturated), t_ns)
    elif topic == "/joint_states":
        append_row(path, topic, per_topic["/joint_states"], [j.position for j in msg.joints], t_ns)
        sample_ns.append(t_ns)


def _timestep(path: str | Path, meta: dict[str, str]) -> float:
    """The recorded timestep [s] (1 ms if none is recorded).

    Raises:
        McapFileError: If it is not a finite number > 0 (the metadata has no CRC: an edited record).
    """
    text = meta.get("timestep_s", "0.001")
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise McapFileError(f"{path} records timestep_s {text!r} in its arm4dof metadata, not a number > 0: the "
                            "metrics cannot be integrated")
    return value
