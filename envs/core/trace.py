"""Per-sample arrays of one simulation of a rollout: what plots, CSV files and videos read.

A :class:`TraceSink` keeps simulation ``member``'s samples k = 0..K (the final sample at
t = T included); :meth:`TraceSink.trace` returns them as a :class:`Trace`, each array with
a leading axis of K + 1 samples. The command at the final sample is the one the policy
computed there, which the run does not apply.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from arm4dof.controllers.errors import is_int
from arm4dof.controllers.robot import Robot
from arm4dof.errors import UsageError

__all__ = ["Trace", "TraceSink"]

_FIELDS = ("time_s", "q_rad", "qd_rad_s", "current_a", "tip_m", "ref_m", "voltage_v", "torque_nm",
           "criterion", "damping", "saturated", "kinetic_energy_j")


@dataclass
class Trace:
    """One simulation's samples.

    Attributes:
        time_s: t [s]. q_rad, qd_rad_s: joint angles [rad] and velocities [rad/s].
        current_a: applied motor currents at t [A] (the winding current clipped to the limit, see
            :mod:`.metrics`). tip_m, ref_m: measured and reference tip [m].
        voltage_v, torque_nm: the command at t: voltages [V] and joint torques the motors apply [N m].
        criterion, damping, saturated: the criterion's value, its damping and saturation flags.
        kinetic_energy_j: 1/2 qd^T M qd, rotors included (eq 41) [J].
        label: a caption (the controller's name, say).
    """

    time_s: NDArray
    q_rad: NDArray
    qd_rad_s: NDArray
    current_a: NDArray
    tip_m: NDArray
    ref_m: NDArray
    voltage_v: NDArray
    torque_nm: NDArray
    criterion: NDArray
    damping: NDArray
    saturated: NDArray
    kinetic_energy_j: NDArray
    label: str = ""

    @property
    def tip_error_m(self) -> NDArray:
        """|x_ref - x| per sample [m]."""
        return np.linalg.norm(self.ref_m - self.tip_m, axis=-1)


class TraceSink:
    """Collect simulation ``member``'s samples up to its own K (``n_steps``; None: every sample).

    The trace keeps the currents the motors apply (``robot.applied_currents``: the winding
    currents clipped to i_max), as the metrics and the logs do. Each field is one array, made at
    the first sample with room for ``n_steps + 1`` samples (or :data:`FIRST_ROWS`) and doubled
    when full, so that a sample costs a row's copy, not an array of its own.

    Raises:
        UsageError: If ``n_steps`` is neither None nor an integer >= 0 (a bool or a float included), or
            ``member`` is not an integer, when the sink is made rather than at its first sample.
    """

    #: Rows made at the first sample when ``n_steps`` is not given.
    FIRST_ROWS = 1024

    def __init__(self, robot: Robot, member: int = 0, n_steps: int | None = None, label: str = "") -> None:
        if not is_int(member):
            raise UsageError(f"member must be an integer (a simulation's index), got {member!r}")
        self.robot, self.member, self.n_steps, self.label = robot, int(member), _check_n_steps(n_steps), label
        self._buf: dict[str, NDArray] = {}
        self._n = 0

    def check_batch(self, batch_size: int) -> None:
        """Raise :class:`UsageError` unless ``member`` is a simulation of a batch of ``batch_size``."""
        if not 0 <= self.member < batch_size:
            raise UsageError(f"a trace of member {self.member} cannot follow a rollout of {batch_size} simulations "
                             f"(members 0 .. {batch_size - 1})")

    def __call__(self, record) -> None:
        i = self.member
        if self.n_steps is not None and record.step[i] > self.n_steps:
            return
        s, r = record.state, record.result
        qd = s.qd[i]
        row = {"time_s": s.time_s[i], "q_rad": s.q[i], "qd_rad_s": qd,
               "current_a": self.robot.applied_currents(s.current_a[i]), "tip_m": s.tip_m[i],
               "ref_m": record.ref.x_m[i], "voltage_v": r.voltage_v[i], "torque_nm": r.torque_nm[i],
               "criterion": r.criterion[i], "damping": r.damping[i], "saturated": r.saturated[i],
               "kinetic_energy_j": 0.5 * qd @ s.mass[i] @ qd}
        if not self._buf or self._n == len(self._buf["time_s"]):
            self._grow(row)
        n = self._n
        for key, value in row.items():
            self._buf[key][n] = value
        self._n = n + 1

    def _grow(self, row: dict) -> None:
        """Make the arrays (first sample: ``n_steps + 1`` or :data:`FIRST_ROWS` rows), or double them."""
        rows = 2 * self._n if self._buf else (self.FIRST_ROWS if self.n_steps is None else self.n_steps + 1)
        for key, value in row.items():
            value = np.asarray(value)
            grown = np.empty((max(rows, 1), *value.shape), dtype=value.dtype)
            if key in self._buf:
                grown[:self._n] = self._buf[key][:self._n]
            self._buf[key] = grown

    def trace(self) -> Trace:
        """The samples collected so far, in arrays of the caller's own (later samples do not change them)."""
        return Trace(**{k: (self._buf[k][:self._n].copy() if self._buf else np.empty(0)) for k in _FIELDS},
                     label=self.label)


def _check_n_steps(n_steps: object) -> int | None:
    """``n_steps`` as an int (it sizes the arrays), or :class:`UsageError` naming it."""
    if n_steps is None:
        return None
    if not is_int(n_steps) or n_steps < 0:
        raise UsageError(f"n_steps must be None or an integer >= 0 (the member's K), got {n_steps!r}")
    return int(n_steps)
