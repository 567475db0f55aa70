"""Reading run logs back: checks, joint trajectories, key metrics, and recovery of torn files.

Everything goes through the official ``mcap`` reader with ``mcap-protobuf-support``'s
decoder; every failure a user can cause (no such file, not MCAP, truncated, damaged) raises
:class:`McapFileError` with a one-line message (for damage: where it is, from
:func:`arm4dof.envs.logs.recovery.scan`). :func:`recover` lives in
:mod:`arm4dof.envs.logs.recover_file`.
"""

from __future__ import annotations

import json
import struct
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from mcap.exceptions import DecoderNotFoundError, McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.writer import MCAP0_MAGIC
from google.protobuf.message import DecodeError
from mcap_protobuf.decoder import DecoderFactory
from zstandard import ZstdError
from numpy.typing import NDArray

from arm4dof.envs.logs.recover_file import RecoverResult, recover
from arm4dof.envs.logs.outputs import check_regular
from arm4dof.errors import McapFileError

__all__ = ["McapFileError", "Trajectory", "check_mcap", "decoded_messages", "read_trajectory",
           "run_info", "recover", "RecoverResult"]

#: What the reader raises on damaged bytes: framing, CRC, zstd or lz4, protobuf, absurd sizes.
#: What reading a damaged file raises; TypeError is protobuf's for a schema record whose bytes were
#: damaged ("Couldn't build proto file into descriptor pool").
_READ_ERRORS = (McapError, ValueError, struct.error, EOFError, KeyError, IndexError, ZstdError, DecodeError,
                MemoryError, RuntimeError, TypeError)


def _recover_hint(path: Path) -> str:
    return f"run 'arm4dof recover {path}' to save its intact chunks"


def _damage_line(path: Path, found) -> str | None:
    """One line naming the first damaged stretch of a :func:`~arm4dof.envs.logs.recovery.scan`
    (and how many more), or None if it found none."""
    from arm4dof.envs.logs.recovery import describe_damage

    if not found.damage:
        return None
    more = f" and {len(found.damage) - 1} more" if len(found.damage) > 1 else ""
    return (f"{path} is corrupt: {len(found.damage)} damaged stretch(es), at {describe_damage(found.damage[0])}"
            f"{more}; {_recover_hint(path)}")


def _corrupt(path: Path, exc: BaseException) -> McapFileError:
    """One line for a file the reader failed on: where its damage is, and what to do."""
    from arm4dof.envs.logs.recovery import scan

    return McapFileError(_damage_line(path, scan(path)) or f"{path} is corrupt ({type(exc).__name__}: {exc}) "
                         f"although every chunk checks: {_recover_hint(path)}")


#: A footer record's bytes: opcode, length and its three fields.
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4


def damage_report(path: str | Path) -> str | None:
    """One line on what :func:`~arm4dof.envs.logs.recovery.scan` finds damaged or repaired in a
    complete file (``inspect`` says what ``recover`` would), or None when it finds nothing."""
    from arm4dof.envs.logs.recovery import scan

    p = check_mcap(path)
    found = scan(p)
    if found.repairs and not found.damage:
        return f"{p} is damaged but every record is whole: {'; '.join(found.repairs)}; {_recover_hint(p)}"
    return _damage_line(p, found)


def check_mcap(path: str | Path) -> Path:
    """Return ``path`` if it is a complete MCAP file (both magics present).

    Raises:
        McapFileError: Missing, not MCAP, or torn (with a hint to ``arm4dof recover``).
    """
    p = Path(path)
    check_regular(p)
    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(len(MCAP0_MAGIC))
        f.seek(max(0, size - len(MCAP0_MAGIC)))
        tail = f.read()
    if head != MCAP0_MAGIC:
        raise McapFileError(f"{p} is not an MCAP file (it does not start with the MCAP magic bytes)")
    if size < 2 * len(MCAP0_MAGIC) + _FOOTER_BYTES or tail != MCAP0_MAGIC:
        raise McapFileError(f"{p} is truncated or was not closed (no footer); "
                            f"run 'arm4dof recover {p}' to save its intact chunks")
    return p


def decoded_messages(path: str | Path, topics: list[str] | None = None) -> Iterator[tuple[Channel, Message, Any]]:
    """Yield ``(channel, message, decoded protobuf)`` of a complete file in log-time order.

    Raises:
        McapFileError: On a bad file or a message that does not decode.
    """
    p = check_mcap(path)
    try:
        with open(p, "rb") as f:
            reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages(topics=topics):
                yield channel, message, decoded
    except DecoderNotFoundError as exc:  # whole, but written by something else
        raise _foreign(p, exc) from exc
    except _READ_ERRORS as exc:
        raise _corrupt(p, exc) from exc


def _foreign(path: Path, exc: DecoderNotFoundError) -> McapFileError:
    """One line for an intact MCAP file whose messages are not protobuf: it is not an arm4dof log."""
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        channels = [] if summary is None else list(summary.channels.values())
    except _READ_ERRORS:
        channels = []
    found = sorted({f"{c.topic} ({c.message_encoding or 'no encoding'})" for c in channels
                    if c.message_encoding != "protobuf"})
    where = (", ".join(found[:3]) + (f" and {len(found) - 3} more" if len(found) > 3 else "")) if found else str(exc)
    return McapFileError(f"{path} is an MCAP file but not an arm4dof log: its messages are not protobuf ({where}); "
                         "arm4dof reads the logs it writes")


@dataclass
class Trajectory:
    """A logged run's joint trajectory and tip paths, enough to replay it without simulating.

    Attributes:
        time_s: Sample times [s], ``(K,)``. joint_names: ``(n,)``. q_rad: ``(K, n)``.
        tip_m, ref_m: Measured and reference tip positions [m], ``(K, 3)``. label: A caption.
    """

    time_s: NDArray
    joint_names: list[str]
    q_rad: NDArray
    tip_m: NDArray
    ref_m: NDArray
    label: str = ""

    @property
    def duration_s(self) -> float:
        """Last sample time minus the first [s]."""
        return float(self.time_s[-1] - self.time_s[0]) if len(self.time_s) else 0.0


def _xyz(pose_msg: Any) -> list[float]:
    p = pose_msg.pose.position
    return [p.x, p.y, p.z]


def read_trajectory(path: str | Path) -> Trajectory:
    """Decode ``/joint_states``, ``/tip`` and ``/tip/reference`` of a run log.

    Raises:
        McapFileError: On a bad file, a file with no joint states, a ``/tip`` or ``/tip/reference``
            sample missing (one of each per joint-state sample), or a sample that is NaN, infinite or
            beyond :data:`MAX_SAMPLE_ABS`, naming the topic and the first bad sample's time.
    """
    t, q, tip, ref, names = [], [], [], [], []
    for channel, message, msg in decoded_messages(path, ["/joint_states", "/tip", "/tip/reference"]):
        if channel.topic == "/joint_states":
            t.append(message.log_time * 1e-9)
            _append(path, channel.topic, q, [j.position for j in msg.joints], message.log_time)
            if names and names != [j.name for j in msg.joints]:
                raise McapFileError(f"{path} has /joint_states of other joints at t = {message.log_time * 1e-9:.6f} s "
                                    "than at its first sample: it is not one run of one model")
            names = [j.name for j in msg.joints]
        else:
            (tip if channel.topic == "/tip" else ref).append(_xyz(msg))
    if not q:
        raise McapFileError(f"{path} has no /joint_states messages to replay")
    per_topic = {"/joint_states": q, "/tip": tip, "/tip/reference": ref}
    missing = [topic for topic, rows in per_topic.items() if len(rows) != len(t)]
    if missing:
        counts = ", ".join(f"{len(rows)} {topic}" for topic, rows in per_topic.items())
        raise McapFileError(f"{path} lacks {' and '.join(missing)} samples ({counts}): a replay needs one of "
                            "each per /joint_states sample")
    time_s = np.array(t)
    for topic, rows in per_topic.items():
        _check_samples(path, topic, time_s, np.array(rows, dtype=float))
    return Trajectory(time_s, names, np.array(q), np.array(tip).reshape(-1, 3),
                      np.array(ref).reshape(-1, 3), label=Path(path).stem)


def _append(path: str | Path, topic: str, rows: list, row: list, t_ns: int) -> None:
    """Append ``row`` (a sample's joints, motors or flags) to ``rows`` if it has as many entries as the first.

    Raises:
        McapFileError: Naming the topic, the sample's log time and both counts.
    """
    if rows and len(row) != len(rows[0]):
        raise McapFileError(f"{path} has a {topic} sample with {len(row)} entries at t = {t_ns * 1e-9:.6f} s, its "
                            f"first has {len(rows[0])}: it is not one run of one model")
    rows.append(row)


#: Largest magnitude of a logged joint angle [rad] or tip coordinate [m] a replay accepts: far beyond any
#: arm's reach or turn, and well below where sin and cos of an angle lose every digit.
MAX_SAMPLE_ABS = 1e6


def _check_samples(path: str | Path, topic: str, time_s: NDArray, values: NDArray) -> None:
    """Refuse samples of ``topic`` that are NaN, infinite or beyond :data:`MAX_SAMPLE_ABS`, naming the first.

    Raises:
        McapFileError: Naming the file, the topic and the first bad sample's log time [s].
    """
    bad = ~np.isfinite(values) | (np.abs(np.nan_to_num(values, nan=0.0)) > MAX_SAMPLE_ABS)
    rows = np.flatnonzero(bad.reshape(len(values), -1).any(axis=1))
    if rows.size:
        raise McapFileError(f"{path} has non-finite or absurd (|value| > {MAX_SAMPLE_ABS:g}) {topic} samples, "
                            f"the first at t = {time_s[rows[0]]:.6f} s: it cannot be replayed")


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
        if channel.topic in ("/tip", "/tip/reference"):
            per_topic[channel.topic].append(_xyz(msg))
        elif channel.topic == "/motors":
            _append(path, channel.topic, per_topic["/motors"], [[m.voltage_v, m.current_a, m.torque_nm]
                                                                 for m in msg.motors], message.log_time)
        elif channel.topic == "/controller":
            _append(path, channel.topic, per_topic["/controller"], list(msg.saturated), message.log_time)
        elif channel.topic == "/joint_states":
            _append(path, channel.topic, per_topic["/joint_states"], [j.position for j in msg.joints], message.log_time)
            sample_ns.append(message.log_time)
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


def metadata_of(path: str | Path) -> dict[str, dict[str, str]]:
    """Every metadata record of a complete file, by name."""
    p = check_mcap(path)
    try:
        with open(p, "rb") as f:
            return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    except _READ_ERRORS as exc:
        raise _corrupt(p, exc) from exc


def metadata_json(meta: dict[str, str], key: str) -> Any:
    """Parse a JSON-valued metadata entry, or return it as is."""
    try:
        return json.loads(meta[key])
    except (KeyError, ValueError):
        return meta.get(key)
