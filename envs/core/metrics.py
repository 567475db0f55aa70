"""The one definition of every run metric, as a sink of the rollout.

Each simulation s has its own run of K_s steps, samples k = 0..K_s (t = k h, the sample at
t = T included). Over that run:

    max, RMS tip error   sqrt(max_k e_k^2), sqrt(sum_k e_k^2 / (K + 1)),  e_k = |x_ref(t_k) - x(t_k)|  [m]
    electrical energy    h sum_{k=1..K} u(k-1) . i(k)    (eq 9's input power; i(k) is the applied
                         current at the end of step k-1, the one that flowed during it)         [J]
    peak |torque|, |u|   over the commands of steps k = 0..K-1, per motor                      [N m], [V]
    peak |current|       over the applied currents of the samples k = 0..K, per motor           [A]
    saturated steps      steps k < K in which any motor saturated, up to a divergence: the policy
                         clipped the voltage or the torque, or MuJoCo's winding current at the
                         step's end lies beyond the current limit (so the torque was clipped)
    q_final              q(t_K)                                                                 [rad]
    diverged             the rollout flagged the simulation at a sample k <= K; every metric but
                         the saturated steps is NaN then
    unreachable          (only when the sink is given the task's flags) the reach's end point lies
                         beyond the arm's reach (``Robot.out_of_reach``): known before the run starts
    energy_balance       (only when the sink is given the robot) the run's energy terms [J], one dict of
                         :data:`~.energy.ENERGY_TERMS` (:mod:`.energy` defines them)
    limit_clamped_steps  (only for a robot with limited joints) steps k < K whose command the hard
                         joint-limit clamp clipped (``ControlResult.limit_clamped``)
    min_limit_margin_rad (likewise) min over k = 0..K and the limited joints of the distance to the
                         nearest limit [rad] (m for a slide), negative past one
    limit_violated_steps (likewise) samples k = 0..K where a limited joint is past its limit (margin < 0):
                         > 0 flags a run the limit handling did not hold (e.g. saturated drives)

**Applied current.** MuJoCo's dcmotor integrates the winding current (``act``, the state's
``current_a``) from the voltage equation (eq 9) without a limit, and clips only the torque it
applies to ``forcerange`` (K i_max). So the current that acts, and that every metric and log
uses, is the applied current ``clip(i, -i_max, i_max)`` = ``actuator_force / K``
(:meth:`~arm4dof.controllers.robot.Robot.applied_currents`); a state's ``current_a`` may exceed
i_max (a reference the motors cannot follow), the applied current never does. The energy pairs
the commanded voltage with the applied current; while the limit holds, a current-limited drive
would lower its terminal voltage, which the model does not describe.

``arm4dof run``, ``arm4dof inspect`` (from the logged messages, whose currents are the applied
ones), the campaign rows and ``arm4dof paper`` all compute them here, from the same numbers,
so they agree to the bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from arm4dof.controllers.limits import limit_margin_rad
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import State
from arm4dof.errors import UsageError

from arm4dof.controllers.compiled import as_c_float64, as_ref_rows, kernels
from .energy import EnergyTerms

_metrics = kernels("envs.core._metrics")  # envs/core/_metrics.pyx, compiled at install

__all__ = ["METRIC_KEYS", "MetricsSink", "add_energy"]

#: Metrics of every run, in order.
METRIC_KEYS = ("max_tip_error_m", "rms_tip_error_m", "q_final_rad", "peak_torque_nm", "peak_voltage_v",
               "peak_current_a", "electrical_energy_j", "saturated_steps", "diverged")

#: A winding current farther than this fraction past the limit means the step clipped the torque.
_PAST_LIMIT = 1e-9


def add_energy(energy_j: NDArray, h_s: float, voltage_v: NDArray, state: State, current_limit_a: NDArray) -> None:
    """``energy_j += h u . i`` for each simulation (in place): the electrical energy of one step, with
    ``voltage_v`` u the voltages applied in it and i the applied current at its end (``state``'s current
    clipped to ``current_limit_a``, the one that flowed during it), as in the electrical energy above [J].
    ``energy_j`` must be a C-ordered float64 array (written in place)."""
    _metrics.add_energy(energy_j, h_s, np.ascontiguousarray(voltage_v, dtype=np.float64), state.buffer,
                        state.layout.offsets(state.batch_size).current_a, current_limit_a)


class MetricsSink:
    """Accumulates :data:`METRIC_KEYS` over each simulation's own run.

    Args:
        n_steps: K of each simulation, ``(B,)``.
        timestep_s: h [s].
        n_joints, n_motors: Sizes of q and of the motor arrays.
        current_limit_a: i_max per motor [A] (``Robot.current_limit_a``); default none, for currents
            that are already the applied ones (a log's).
        unreachable: The task's flags ``(B,)`` (``ReachTask.unreachable``), reported as ``unreachable``;
            default not reported.
        robot: The arm, to report ``energy_balance`` (:mod:`.energy`; :meth:`__call__` only); default not reported.
    """

    def __init__(self, n_steps: NDArray, timestep_s: float, *, n_joints: int, n_motors: int,
                 current_limit_a: ArrayLike | None = None, unreachable: ArrayLike | None = None,
                 robot: Robot | None = None) -> None:
        self.n_steps = np.asarray(n_steps, dtype=np.int64).reshape(-1)
        self.timestep_s = float(timestep_s)
        b = self.n_steps.size
        self.current_limit_a = np.broadcast_to(np.inf if current_limit_a is None else np.asarray(
            current_limit_a, dtype=float), (n_motors,)).copy()
        self.unreachable = None if unreachable is None else np.broadcast_to(np.asarray(unreachable, dtype=bool),
                                                                            (b,)).copy()
        self.max_sq, self.sum_sq, self.power_sum = np.zeros(b), np.zeros(b), np.zeros(b)
        self.peak_tau, self.peak_u, self.peak_i = (np.zeros((b, n_motors)) for _ in range(3))
        self.saturated = np.zeros(b, dtype=np.int64)
        self.q_final = np.full((b, n_joints), np.nan)
        self.diverged = np.zeros(b, dtype=bool)
        self._u_prev = np.zeros((b, n_motors))
        self._fine = np.zeros(b, dtype=bool)
        self._flagged_prev = np.zeros(b, dtype=bool)
        self.energy = None if robot is None else EnergyTerms(robot, self.n_steps, self.timestep_s)
        self.limits = robot.limits if robot is not None and robot.limits.any else None
        self.clamped_steps, self.min_margin = np.zeros(b, dtype=np.int64), np.full(b, np.inf)
        self.violated_steps = np.zeros(b, dtype=np.int64)

    def check_batch(self, batch_size: int) -> None:
        """Raise :class:`UsageError` unless this sink accumulates ``batch_size`` simulations."""
        if self.n_steps.size != batch_size:
            raise UsageError(f"a sink of the metrics of {self.n_steps.size} simulations cannot follow a rollout of "
                             f"{batch_size}: make it for the rollout's task")

    @classmethod
    def for_task(cls, task, robot: Robot) -> "MetricsSink":
        """The sink of a rollout of ``task`` on ``robot``: its step counts, timestep, sizes, the motors'
        current limits, the energy balance and, for a :class:`~.task.ReachTask`, its ``unreachable`` flags."""
        flags = getattr(task, "unreachable", None)
        return cls(task.n_steps, task.timestep_s, n_joints=robot.nv, n_motors=robot.gear.size,
                   current_limit_a=robot.current_limit_a, unreachable=None if flags is None else flags(robot),
                   robot=robot)

    def add(self, k: NDArray, x_ref: NDArray, tip: NDArray, current: NDArray, q: NDArray, torque: NDArray,
            voltage: NDArray, saturated: NDArray, diverged: NDArray | None = None) -> None:
        """Add one sample of every simulation (arrays ``(B, ...)``; ``k`` ``(B,)`` int; ``current`` the winding
        currents, clipped here to the limit; ``diverged`` the rollout's flags, default none). Any layout is
        taken: the kernel reads C-ordered copies, but of ``x_ref`` only when it is not rows of adjacent, aligned
        floats at some stride (:data:`~arm4dof.controllers.compiled.as_ref_rows`: a broadcast reach is read as
        it is)."""
        k, saturated = np.ascontiguousarray(k, dtype=np.int64), np.ascontiguousarray(saturated, dtype=bool)
        tip, current, q, torque, voltage = (np.ascontiguousarray(a, dtype=np.float64)
                                            for a in (tip, current, q, torque, voltage))
        x_ref = as_ref_rows(x_ref)
        diverged = self._fine if diverged is None else np.ascontiguousarray(diverged, dtype=bool)
        _metrics.accumulate(k, self.n_steps, x_ref, tip, current, self.current_limit_a, q, torque, voltage, saturated,
                            self._u_prev, diverged, self.max_sq, self.sum_sq, self.power_sum, self.peak_tau,
                            self.peak_u, self.peak_i, self.saturated, self.q_final, self.diverged,
                            self._flagged_prev, _PAST_LIMIT)
        self._u_prev = voltage

    def __call__(self, record) -> None:
        """Add a :class:`~.rollout.StepRecord`: :meth:`add`'s sums, with the state's fields read from its
        buffer by the kernels."""
        s, r = record.state, record.result
        at = s.layout.offsets(s.batch_size)
        voltage = as_c_float64(r.voltage_v)
        _metrics.accumulate_state(record.step, self.n_steps, as_ref_rows(record.ref.x_m), s.buffer, at,
                                  as_c_float64(r.torque_nm), voltage, np.ascontiguousarray(r.saturated, dtype=bool),
                                  self.current_limit_a,
                                  self._u_prev, record.diverged, self.max_sq, self.sum_sq, self.power_sum,
                                  self.peak_tau, self.peak_u, self.peak_i, self.saturated, self.q_final,
                                  self.diverged, self._flagged_prev, _PAST_LIMIT)
        self._u_prev = voltage
        if self.energy is not None:
            self.energy.add_state(record.step, self.diverged, s.buffer, at)
        if self.limits is not None:
            self._add_limits(record.step, s.q, r.limit_clamped)

    def _add_limits(self, k: NDArray, q: NDArray, clamped: NDArray | None) -> None:
        """The joint-limit terms of one sample: the margin over k <= K, the clamp over k < K, not after a divergence."""
        inside = (k <= self.n_steps) & ~self.diverged
        margin = limit_margin_rad(self.limits, q)
        self.min_margin = np.where(inside, np.minimum(self.min_margin, margin), self.min_margin)
        self.violated_steps += inside & (margin < 0.0)
        if clamped is not None:
            self.clamped_steps += inside & (k < self.n_steps) & clamped

    def metrics(self) -> list[dict[str, Any]]:
        """One dict of :data:`METRIC_KEYS` per simulation; NaN where it diverged within its run."""
        bad = self.diverged
        rms = np.sqrt(self.sum_sq / (self.n_steps + 1))
        values = {"max_tip_error_m": np.sqrt(self.max_sq), "rms_tip_error_m": rms,
                  "q_final_rad": self.q_final, "peak_torque_nm": self.peak_tau, "peak_voltage_v": self.peak_u,
                  "peak_current_a": self.peak_i, "electrical_energy_j": self.power_sum * self.timestep_s}
        balances = None if self.energy is None else self.energy.balances(values["electrical_energy_j"],
                                                                         self.q_final, bad)
        columns = {key: np.where(bad.reshape((-1,) + (1,) * (np.ndim(v) - 1)), np.nan, v).tolist()
                   for key, v in values.items()}  # Python floats, NaN where the run diverged
        columns["saturated_steps"], columns["diverged"] = self.saturated.tolist(), bad.tolist()
        if self.unreachable is not None:
            columns["unreachable"] = self.unreachable.tolist()
        if balances is not None:
            columns["energy_balance"] = balances
        if self.limits is not None:
            columns["limit_clamped_steps"] = self.clamped_steps.tolist()
            columns["min_limit_margin_rad"] = np.where(bad, np.nan, self.min_margin).tolist()
            columns["limit_violated_steps"] = self.violated_steps.tolist()
        return [dict(zip(columns, row)) for row in zip(*columns.values())]
