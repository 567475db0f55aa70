"""A run log's joint trajectory and tip paths, read back for a replay without simulating.

:func:`read_trajectory` decodes ``/joint_states``, ``/tip`` and ``/tip/reference`` of a complete
log (through :func:`~arm4dof.envs.logs.mcap_io.decoded_messages`) into a :class:`Trajectory`, and
refuses, with :class:`~arm4dof.errors.McapFileError`, a log whose samples do not line up or hold
values no replay can draw. :func:`position_xyz` and :func:`append_row` are the per-message pieces
that :mod:`arm4dof.envs.logs.log_summary` shares.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from arm4dof.envs.logs.mcap_io import decoded_messages
from arm4dof.errors import McapFileError

__all__ = ["MAX_SAMPLE_ABS", "Trajectory", "append_row", "position_xyz", "read_trajectory"]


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


def position_xyz(pose_msg: Any) -> list[float]:
    """The ``[x, y, z]`` [m] of a decoded ``PoseInFrame`` message (``/tip``, ``/tip/reference``)."""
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
            append_row(path, channel.topic, q, [j.position for j in msg.joints], message.log_time)
            if names and names != [j.name for j in msg.joints]:
                raise McapFileError(f"{path} has /joint_states of other joints at t = {message.log_time * 1e-9:.6f} s "
                                    "than at its first sample: it is not one run of one model")
            names = [j.name for j in msg.joints]
        else:
            (tip if channel.topic == "/tip" else ref).append(position_xyz(msg))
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


def append_row(path: str | Path, topic: str, rows: list, row: list, t_ns: int) -> None:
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
