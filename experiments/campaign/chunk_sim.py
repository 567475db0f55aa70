"""One ``mujoco.batch.Batch`` of campaign runs: initial state, control step, metrics.

:class:`ChunkSim` owns a batch, the runs' references and the running metrics of
:func:`arm4dof.experiments.reach.run_reach` (max/rms tip error over the state at every
step and at T, peaks, ``∫ Σ u i dt``, saturated steps), accumulated step by step
with each run masked to its own [0, T].
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from mujoco import batch as mjbatch
from numpy.typing import NDArray

from arm4dof.controllers import BATCH_FIELDS, Controller, Reference, Robot, State
from arm4dof.envs.gym.task import DIVERGENCE_WARNINGS, solve_ik
from arm4dof.envs.core.trajectory import PAPER_BUMP_M, HumanLikeReach

from .chunk_metrics import control_metrics, health, observe_metrics
from .runspec import RunSpec

__all__ = ["ChunkSim"]

#: ``u_prev`` of :func:`~.chunk_metrics.observe_metrics` before the first control step (no rows: no power yet).
_NO_VOLTAGE = np.empty((0, 0))

_VEL = mujoco.mjtStage.mjSTAGE_VEL
#: Warning columns that mean a simulation diverged.
_DIVERGENCE_COLS = np.array(sorted(DIVERGENCE_WARNINGS))


def initial_q(robot: Robot, runs: list[RunSpec]) -> NDArray:
    """q0 per run: the inverse kinematics of its start point plus ``noise_rad * N(0, 1)`` from its seed."""
    scratch = mujoco.MjData(robot.model)
    cache: dict[tuple, NDArray] = {}
    q0 = np.empty((len(runs), robot.model.nq))
    for i, run in enumerate(runs):
        start = tuple(float(v) for v in run.start_m)
        if start not in cache:
            cache[start] = solve_ik(robot, scratch, np.array(start))
        q0[i] = cache[start]
        if run.noise_rad:  # noise 0 adds exactly nothing: skip the generator (~15 us a run)
            q0[i, robot.qpos_index] += run.noise_rad * np.random.default_rng(run.seed).standard_normal(robot.nv)
    return q0


class ChunkSim:
    """A batch of runs stepped by one controller, with per-run metrics.

    Args:
        model: The (motor-scaled) model.
        robot: Its :class:`~controllers.Robot`.
        runs: The runs of this batch.
        controller: The batch's controller (one object per batch: some keep state).
        nthread: C threads of the batch; 0 uses every CPU.
    """

    def __init__(self, model: mujoco.MjModel, robot: Robot, runs: list[RunSpec], controller: Controller,
                 *, nthread: int = 0) -> None:
        self.robot, self.controller, self.h = robot, controller, model.opt.timestep
        n, nu = len(runs), model.nu
        self.batch = mjbatch.Batch(model, n, nthread, persistent=True)
        self.fields = {name: self.batch.bind(name) for name in BATCH_FIELDS}  # before the first call
        self.ctrl = self.batch.bind("ctrl")
        self.reach = HumanLikeReach(np.array([r.start_m for r in runs], dtype=float),
                                    np.array([r.end_m for r in runs], dtype=float),
                                    np.array([r.duration_s for r in runs], dtype=float), PAPER_BUMP_M)
        self.n_steps = np.array([int(round(r.duration_s / self.h)) for r in runs])
        self._end_steps = set(self.n_steps.tolist())
        self._reference_table()
        self.max_sq, self.sum_sq = np.zeros(n), np.zeros(n)  # max and sum of |x_ref - x|^2 [m^2]
        self.peak_tau, self.peak_u = np.zeros((n, nu)), np.zeros((n, nu))
        self.power_sum, self.saturated = np.zeros(n), np.zeros(n, dtype=np.int64)  # sum of u i [W]
        self.q_final = np.full((n, robot.nv), np.nan)
        self.diverged = np.zeros(n, dtype=bool)
        self._u_prev: NDArray | None = None
        self._resets = 0
        self._warn = self._warnings()
        self._warn_total = int(self._warn.sum())
        self._start(initial_q(robot, runs))

    def _reference_table(self) -> None:
        """Tabulate the reference over the step index for the distinct reaches of the runs.

        MuJoCo advances every simulation's clock by ``time += h``; ``self._times`` repeats that
        sum, and at step k, when every run's clock reads ``self._times[k]`` (always, unless a
        diverged run was reset), the reference is row k of the table: the same elementwise
        arithmetic on the same numbers as :class:`HumanLikeReach` at that time, so the same bits.
        """
        keys = np.concatenate([self.reach.start_m, self.reach.end_m, self.reach.duration_s[:, None]], axis=1)
        uniq, index = np.unique(keys, axis=0, return_inverse=True)
        self._reach_index = index.reshape(-1)
        times, t = np.empty(int(self.n_steps.max()) + 1), 0.0
        for k in range(len(times)):
            times[k] = t
            t += self.h
        self._times, self._table = times, None
        if len(uniq) * len(times) <= 200_000:  # at most ~14 MB; else evaluate step by step
            distinct = HumanLikeReach(uniq[:, 0:3], uniq[:, 3:6], uniq[:, 6], PAPER_BUMP_M)
            self._table = distinct(times[:, None])  # 3 x (K + 1, G, 3)
            if len(uniq) == 1:  # one reach for the batch: row k is a read-only (B, 3) view of it
                self._table = tuple(np.broadcast_to(v, (len(times), len(index), 3)) for v in self._table)

    def _start(self, q0: NDArray) -> None:
        """Set q0, then qd0 = the controller's start velocity for xd_ref(0) (as ``consistent_start``)."""
        self.fields["qpos"][:] = q0
        self.batch.forward()
        self._check_divergence(0)
        state = State.from_batch(self.robot, self.fields)
        ref = Reference(*self.reach(np.zeros(len(self.n_steps))))
        self.fields["qvel"][:] = self.controller.start_velocity(state, ref)
        self.batch.forward()

    def _check_divergence(self, k: int) -> None:
        """Flag runs whose state is not finite or that raised a divergence warning; reset them."""
        f = self.fields
        warn = self._warnings()
        bad = (warn != self._warn).any(axis=1)
        bad |= ~(np.isfinite(f["qpos"]).all(axis=1) & np.isfinite(f["qvel"]).all(axis=1)
                 & np.isfinite(f["act"]).all(axis=1))
        self._warn, self._warn_total = warn, int(warn.sum())
        new = bad & ~self.diverged
        if new.any():
            self.diverged |= new & (k <= self.n_steps)
            self.batch.reset(np.flatnonzero(new))  # a finite state keeps the controller running
            self._resets += 1  # their clocks restart: the reference table no longer applies to all

    def _warnings(self) -> NDArray:
        """Counts of the divergence warnings per simulation, ``(B, 3)`` (a copy)."""
        return self.batch.warning[:, _DIVERGENCE_COLS, 1]  # an index array: a copy

    def _read_state(self, k: int) -> State:
        """State k, after :meth:`_check_divergence` unless nothing can have diverged.

        The common case is one compiled pass (:func:`~.chunk_metrics.health`): every qpos, qvel and act is
        finite, and the divergence warnings' total is unchanged (counts only grow between
        resets, so an unchanged total means no new warning). ``State.q`` and ``State.qd``
        hold every qpos and qvel (a :class:`Robot` has hinge and slide joints only).
        """
        state = State.from_batch(self.robot, self.fields)
        finite, warn_total = health(state.q, state.qd, self.fields["act"], self.batch.warning, _DIVERGENCE_COLS)
        if finite and warn_total == self._warn_total:
            return state
        self._check_divergence(k)
        return State.from_batch(self.robot, self.fields)

    def reference(self, k: int, time_s: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """x, xd, xdd of every run at step k, whose clocks read ``time_s``, each ``(B, 3)``.

        Row k of the table while no run was reset (every clock reads ``self._times[k]``), else
        for the clocks that still do; the reach itself otherwise.
        """
        if self._table is None or k >= len(self._times):
            return self.reach(time_s)
        if self._resets and not (time_s == self._times[k]).all():
            return self.reach(time_s)
        if self._table[0].strides[1] == 0:  # one reach, broadcast over the batch
            return tuple(v[k] for v in self._table)
        return tuple(v[k][self._reach_index] for v in self._table)

    def observe(self, k: int) -> tuple[State, tuple[NDArray, NDArray, NDArray]]:
        """Read state k (after k steps), add its terms to the metrics; return it and the reference."""
        state = self._read_state(k)
        ref = self.reference(k, state.time_s)
        # The current after step k-1 flows during that step: u(k-1) . i(k) is its power.
        u_prev = _NO_VOLTAGE if self._u_prev is None else self._u_prev
        observe_metrics(k, self.n_steps, ref[0], state.tip_m, u_prev, state.current_a,
                         self.max_sq, self.sum_sq, self.power_sum)
        if k in self._end_steps:
            at_end = self.n_steps == k
            self.q_final[at_end] = state.q[at_end]
        return state, ref

    def control(self, k: int) -> None:
        """Observe state k, run the controller and write the voltages for step k.

        The controller skips its per-step input checks (``validate=False``): the state comes
        from a batch that :meth:`_read_state` keeps finite, the reference from a validated
        :class:`~arm4dof.envs.core.trajectory.HumanLikeReach`.
        """
        state, ref = self.observe(k)
        res = self.controller(state, Reference(*ref), validate=False)
        self.ctrl[:] = res.voltage_v
        control_metrics(k, self.n_steps, res.torque_nm, res.voltage_v, res.saturated,
                         self.peak_tau, self.peak_u, self.saturated)
        self._u_prev = res.voltage_v

    def step(self) -> None:
        """Advance every simulation by one step and make its position and velocity stages current."""
        try:
            self.batch.step(stage=_VEL)
        except mjbatch.SimulationError as exc:
            self.diverged[np.asarray(exc.ids, dtype=int)] = True

    def metrics(self) -> list[dict[str, Any]]:
        """One dict of :data:`~arm4dof.experiments.campaign.runspec.METRIC_KEYS` per run; NaN where diverged."""
        rms, max_err = np.sqrt(self.sum_sq / (self.n_steps + 1)), np.sqrt(self.max_sq)
        energy = self.power_sum * self.h  # integral of u i dt [J]
        out = []
        for i in range(len(self.n_steps)):
            bad = bool(self.diverged[i])
            val = (lambda x: float("nan") if bad else float(x))  # noqa: E731
            vec = (lambda x: [float("nan")] * len(x) if bad else [float(v) for v in x])  # noqa: E731
            out.append({
                "max_tip_error_m": val(max_err[i]), "rms_tip_error_m": val(rms[i]),
                "q_final_rad": vec(self.q_final[i]), "peak_torque_nm": vec(self.peak_tau[i]),
                "peak_voltage_v": vec(self.peak_u[i]), "electrical_energy_j": val(energy[i]),
                "saturated_steps": int(self.saturated[i]), "diverged": bad,
            })
        return out
