"""The one definition of every run metric, as a sink of the rollout.

Each simulation s has its own run of K_s steps, samples k = 0..K_s (t = k h, the sample at
t = T included). Over that run:

    max, RMS tip error   sqrt(max_k e_k^2), sqrt(sum_k e_k^2 / (K + 1)),  e_k = |x_ref(t_k) - x(t_k)|  [m]
    electrical energy    h sum_{k=1..K} u(k-1) . i(k)    (eq 9's input power; the current i(k) at the
                         end of step k-1 flowed during it)                                        [J]
    peak |torque|, |u|   over the commands of steps k = 0..K-1, per motor                      [N m], [V]
    peak |current|       over the samples k = 0..K, per motor                                   [A]
    saturated steps      steps k < K in which any motor saturated (voltage or current limit), up to
                         a divergence
    q_final              q(t_K)                                                                 [rad]
    diverged             the rollout flagged the simulation at a sample k <= K; every metric but
                         the saturated steps is NaN then

``arm4dof run``, ``arm4dof inspect`` (from the logged messages), the campaign rows and
``arm4dof paper`` all compute them here, from the same numbers, so they agree to the bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from arm4dof.controllers.jit import kernel
from arm4dof.controllers.state import State

__all__ = ["METRIC_KEYS", "MetricsSink", "add_energy"]

#: Metrics of every run, in order.
METRIC_KEYS = ("max_tip_error_m", "rms_tip_error_m", "q_final_rad", "peak_torque_nm", "peak_voltage_v",
               "peak_current_a", "electrical_energy_j", "saturated_steps", "diverged")


@kernel
def _accumulate(k, n_steps, x_ref, tip, current, q, torque, voltage, saturated, u_prev, diverged,
                max_sq, sum_sq, power_sum, peak_tau, peak_u, peak_i, saturated_steps, q_final, diverged_in_run):
    """Add sample k of each simulation still inside its run (in place); see the module docstring."""
    for s in range(n_steps.shape[0]):
        ks, kk = k[s], n_steps[s]
        if ks > kk or diverged_in_run[s]:
            continue
        if diverged[s]:
            diverged_in_run[s] = True
            continue
        sq = (x_ref[s, 0] - tip[s, 0]) ** 2 + (x_ref[s, 1] - tip[s, 1]) ** 2 + (x_ref[s, 2] - tip[s, 2]) ** 2
        max_sq[s] = max(max_sq[s], sq)
        sum_sq[s] += sq
        power = 0.0  # [W]
        for a in range(current.shape[1]):
            peak_i[s, a] = max(peak_i[s, a], abs(current[s, a]))
            power += u_prev[s, a] * current[s, a]
        if ks >= 1:
            power_sum[s] += power
        if ks < kk:
            any_saturated = False
            for a in range(torque.shape[1]):
                peak_tau[s, a] = max(peak_tau[s, a], abs(torque[s, a]))
                peak_u[s, a] = max(peak_u[s, a], abs(voltage[s, a]))
                any_saturated |= saturated[s, a]
            saturated_steps[s] += any_saturated
        else:
            for d in range(q.shape[1]):
                q_final[s, d] = q[s, d]


def add_energy(energy_j: NDArray, h_s: float, voltage_v: NDArray, state: State) -> None:
    """``energy_j += h u . i`` for each simulation (in place): the electrical energy of one step, with
    ``voltage_v`` u the voltages applied in it and ``state`` the state at its end (the current i that
    flowed during it), as in the metrics' electrical energy above [J]."""
    _add_energy(energy_j, h_s, voltage_v, state.buffer, state.layout.offsets(state.batch_size).current_a)


@kernel
def _add_energy(energy, h, voltage, buffer, current_at):
    n = voltage.shape[1]
    for s in range(energy.shape[0]):
        power = 0.0  # [W]
        for a in range(n):
            power += voltage[s, a] * buffer[current_at + s * n + a]
        energy[s] += h * power


class MetricsSink:
    """Accumulates :data:`METRIC_KEYS` over each simulation's own run.

    Args:
        n_steps: K of each simulation, ``(B,)``.
        timestep_s: h [s].
        n_joints, n_motors: Sizes of q and of the motor arrays.
    """

    def __init__(self, n_steps: NDArray, timestep_s: float, *, n_joints: int, n_motors: int) -> None:
        self.n_steps = np.asarray(n_steps, dtype=np.int64).reshape(-1)
        self.timestep_s = float(timestep_s)
        b = self.n_steps.size
        self.max_sq, self.sum_sq, self.power_sum = np.zeros(b), np.zeros(b), np.zeros(b)
        self.peak_tau, self.peak_u, self.peak_i = (np.zeros((b, n_motors)) for _ in range(3))
        self.saturated = np.zeros(b, dtype=np.int64)
        self.q_final = np.full((b, n_joints), np.nan)
        self.diverged = np.zeros(b, dtype=bool)
        self._u_prev = np.zeros((b, n_motors))
        self._fine = np.zeros(b, dtype=bool)

    def add(self, k: NDArray, x_ref: NDArray, tip: NDArray, current: NDArray, q: NDArray, torque: NDArray,
            voltage: NDArray, saturated: NDArray, diverged: NDArray | None = None) -> None:
        """Add one sample of every simulation (arrays ``(B, ...)``; ``k`` ``(B,)`` int; ``diverged`` the
        rollout's flags, default none)."""
        _accumulate(k, self.n_steps, x_ref, tip, current, q, torque, voltage, saturated, self._u_prev,
                    self._fine if diverged is None else diverged, self.max_sq, self.sum_sq, self.power_sum,
                    self.peak_tau, self.peak_u, self.peak_i, self.saturated, self.q_final, self.diverged)
        self._u_prev = voltage

    def __call__(self, record) -> None:
        """Add a :class:`~.rollout.StepRecord`."""
        s, r = record.state, record.result
        self.add(record.step, record.ref.x_m, s.tip_m, s.current_a, s.q, r.torque_nm, r.voltage_v, r.saturated,
                 record.diverged)

    def metrics(self) -> list[dict[str, Any]]:
        """One dict of :data:`METRIC_KEYS` per simulation; NaN where it diverged within its run."""
        bad = self.diverged
        rms = np.sqrt(self.sum_sq / (self.n_steps + 1))
        values = {"max_tip_error_m": np.sqrt(self.max_sq), "rms_tip_error_m": rms,
                  "q_final_rad": self.q_final, "peak_torque_nm": self.peak_tau, "peak_voltage_v": self.peak_u,
                  "peak_current_a": self.peak_i, "electrical_energy_j": self.power_sum * self.timestep_s}
        out = []
        for i in range(self.n_steps.size):
            row: dict[str, Any] = {}
            for key, v in values.items():
                x = np.full_like(v[i], np.nan) if bad[i] else v[i]
                row[key] = x.tolist() if np.ndim(x) else float(x)
            row["saturated_steps"], row["diverged"] = int(self.saturated[i]), bool(bad[i])
            out.append(row)
        return out
