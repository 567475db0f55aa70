"""The closed loop, written once: B simulations (B = 1 included) stepped through a stepper.

One control step of a rollout, for every simulation at once::

    observe:  State of the stepper -> divergence test -> reference x_ref(t) of the task
    control:  policy(State, Reference) -> ControlResult (criterion, eq 53, motor inversion,
              or an agent's action) -> ctrl = voltages -> every sink gets the StepRecord
    advance:  one timestep of the stepper

``run`` repeats control and advance for the task's longest run and ends with one more
control at t = T, not applied, so that every sink also sees the final sample. Outputs
(metrics, MCAP logs, traces for plots and video, dataset rows, environment observations)
are sinks or readers of this loop; none steps MuJoCo itself.

Divergence: a simulation whose state is not finite, that raised MuJoCo's BADQPOS, BADQVEL
or BADQACC warning, or that the batch reported as failed, is flagged in :attr:`Rollout.diverged`
and reset to the model's reference state on its own clock (the time it would have had), so
that the rest of the batch runs on and its reference stays that of its time; the flag is the
result, never an exception. Which divergences count for a run's metrics (those within its own
[0, T]) is the metrics sink's rule.
"""

from __future__ import annotations

import contextlib
import threading
from dataclasses import dataclass
from typing import Protocol, Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from arm4dof.controllers.base import ControlResult, Reference
from arm4dof.controllers.errors import check_int_in
from arm4dof.controllers.state import State

from arm4dof.errors import UsageError

from arm4dof.controllers.compiled import kernels
from .same_arm import check_same_arm
from .stepper import Stepper
from .start import SeededGenerators, StartNoise
from .task import MAX_STEPS
from .timers import timers_stopped

_rollout = kernels("envs.core._rollout")  # envs/core/_rollout.pyx, compiled at install

__all__ = ["DIVERGENCE_WARNINGS", "Policy", "Sink", "StepRecord", "Rollout"]

#: Warnings that mean a simulation diverged (after them MuJoCo resets that simulation itself).
DIVERGENCE_WARNINGS = np.array(sorted(int(w) for w in (
    mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)))


class Policy(Protocol):
    """What drives the arm: a criterion of :mod:`arm4dof.controllers`, or an agent's action."""

    def __call__(self, state: State, ref: Reference) -> ControlResult: ...

    def start_velocity(self, state: State, ref: Reference) -> NDArray: ...

    def reset(self, ids: NDArray | None = None) -> None: ...


@dataclass(slots=True)  # built every step: a slotted record, read-only by convention
class StepRecord:
    """One instant of every simulation, as each sink receives it (arrays ``(B, ...)``; read, don't keep).

    Attributes:
        step: Steps each simulation has taken since its start, k, ``(B,)`` int; t = k h.
        state: The state at t. ref: The reference at t. result: The policy's command at t
            (at the final sample t = T it is computed but not applied).
        diverged: Simulations that diverged so far, ``(B,)`` bool.
    """

    step: NDArray
    state: State
    ref: Reference
    result: ControlResult
    diverged: NDArray


class Sink(Protocol):
    """An output of a rollout: called with every :class:`StepRecord`, in order. A sink sized for a batch may
    also have ``check_batch(batch_size)``, which the rollout calls when it is made (raising UsageError)."""

    def __call__(self, record: StepRecord) -> None: ...


class Rollout:
    """The closed loop of one stepper, task and policy, with sinks.

    Args:
        stepper: :class:`~.stepper.DataStepper` or :class:`~.stepper.BatchStepper`.
        task: :class:`~.task.ReachTask` or :class:`~.task.PathTask` of the same batch size.
        policy: A controller, or an action policy.
        sinks: Outputs, called with every record.
        noise: The start noise (see :mod:`.task`).
        seeds: One seed per simulation for the start noise (default 0, 1, ..., B - 1).
        rngs: Or the generators themselves, one per simulation (an environment's own).

    Raises:
        UsageError: If the task's batch or timestep is not the stepper's, the policy is not callable or its
            robot does not stand for the stepped model (:func:`~.same_arm.check_same_arm`), the task's given start angles
            or velocities do not fit the model, ``seeds``/``rngs`` do not have one entry per simulation, or a
            sink's ``check_batch`` refuses the batch.
    """

    def __init__(self, stepper: Stepper, task, policy: Policy, *, sinks: Sequence[Sink] = (),
                 noise: StartNoise | None = None, seeds: Sequence[int | None] | None = None,
                 rngs: Sequence[np.random.Generator] | None = None) -> None:
        self.stepper, self.task, self.policy = stepper, task, policy
        self.robot, self.batch_size = stepper.robot, stepper.batch_size
        _check_pairing(stepper, task, policy, seeds, rngs)
        self.sinks, self.noise = list(sinks), noise or StartNoise()
        for sink in self.sinks:  # before the run, not at the first record
            getattr(sink, "check_batch", lambda batch: None)(self.batch_size)
        n = self.batch_size
        self.rngs = list(rngs) if rngs is not None else SeededGenerators(range(n) if seeds is None else seeds)
        self.step_count = np.zeros(n, dtype=np.int64)
        self.clock_s = np.zeros(n)  # each simulation's time, summed as MuJoCo sums it (time += h)
        self.diverged = np.zeros(n, dtype=bool)
        self._sync_k: int | None = 0  # the step count of every clock, None once they may differ
        self._cached: tuple[State, Reference] | None = None
        self._warn_total = 0
        self._everyone = np.ones(n, dtype=bool)
        self._warnings_reset = np.zeros(stepper.warnings.shape, dtype=np.int64)  # counted before divergence resets
        self._warnings_seen = np.zeros(stepper.warnings.shape, dtype=np.int64)  # as of warnings_raised's last call

    @property
    def n_steps(self) -> NDArray:
        """Steps of each simulation's run, K = round(T / h), ``(B,)``."""
        return self.task.n_steps

    def start(self, ids: NDArray | None = None) -> None:
        """Put simulations ``ids`` (default all: distinct indices in increasing order) at the task's start state
        (rule in :mod:`.task`); UsageError for other ``ids``."""
        everyone = ids is None
        ids = np.arange(self.batch_size) if everyone else _member_ids(ids, self.batch_size)
        nv = self.robot.nv
        q0 = self.task.start_q(self.robot, ids) + self.noise.draw("q_rad", self.rngs, ids, nv)
        self.stepper.set_state(ids, q0, np.zeros((len(ids), nv)))
        state = self.stepper.state()
        qd0 = self.task.start_qd(ids, self.policy.start_velocity(state, self.task.reference(state.time_s))[ids])
        self.stepper.set_state(ids, q0, qd0 + self.noise.draw("qd_rad_s", self.rngs, ids, nv))
        if everyone:
            self.policy.reset()
        else:
            self.policy.reset(ids)  # a stateful criterion restarts for these members only
        self.step_count[ids], self.clock_s[ids], self.diverged[ids] = 0, 0.0, False
        self._warnings_reset[ids], self._warnings_seen[ids] = 0, self.stepper.warnings[ids]  # the start's own
        self._sync_k = 0 if everyone or self._sync_k == 0 else None
        self._warn_total, self._cached = -1, None  # the next observe tests every simulation (a start can fail)

    def warnings_raised(self, active: NDArray | None = None) -> NDArray | None:
        """Which of MuJoCo's warnings each simulation (of ``active``, default all) raised since the last
        call or its start, those a divergence reset cleared included: ``(B, mjNWARNING)`` bool, or
        None if none was."""
        now = np.ascontiguousarray(self.stepper.warnings, dtype=np.int64)  # MuJoCo's int counters, maybe strided
        raised, any_raised = _rollout.raised(now, self._warnings_reset, self._warnings_seen,
                                             self._everyone if active is None else active)
        return raised if any_raised else None

    def _divergence_warning_total(self) -> int:
        return int(self.stepper.warnings[:, DIVERGENCE_WARNINGS].sum())

    def observe(self) -> tuple[State, Reference]:
        """The state and reference now (cached until the next :meth:`advance`), after the divergence test."""
        if self._cached is None:
            state, finite, total = self.stepper.state_and_health(DIVERGENCE_WARNINGS)
            if not finite or total != self._warn_total:
                self._handle_divergence(state)
                state = self.stepper.state()
            # the stepper's live clocks, whose values state.time_s copies (read now, not kept; no view to make)
            self._cached = (state, self.task.reference(self.stepper.fields["time"], self._sync_k))
        return self._cached

    def _handle_divergence(self, state: State) -> None:
        """Flag and reset the simulations that diverged since the last test."""
        counts = self.stepper.warnings[:, DIVERGENCE_WARNINGS]
        bad = ~(np.isfinite(state.q).all(axis=1) & np.isfinite(state.qd).all(axis=1)
                & np.isfinite(self.stepper.fields["act"]).all(axis=1)) | (counts.sum(axis=1) > 0)
        self._flag(bad)

    def _flag(self, bad: NDArray) -> None:
        """Flag the ``bad`` simulations and reset them to a finite state on their own clocks."""
        if bad.any():
            self.diverged |= bad
            ids = np.flatnonzero(bad)
            self._warnings_reset[ids] += self.stepper.warnings[ids]
            self.stepper.reset(ids, self.clock_s[ids])
        self._warn_total = self._divergence_warning_total()

    def invalidate(self) -> None:
        """Forget the observed state: the next :meth:`observe` reads the stepper again (after the
        caller wrote to it directly)."""
        self._cached = None

    def control(self) -> StepRecord:
        """Run the policy on the current state, write its voltages, and feed every sink."""
        state, ref = self.observe()
        result = self.policy(state, ref)
        self.stepper.ctrl[:] = result.voltage_v
        record = StepRecord(self.step_count, state, ref, result, self.diverged)
        for sink in self.sinks:
            sink(record)
        return record

    def advance(self, active: NDArray | None = None) -> None:
        """One timestep of the simulations in ``active`` (default all)."""
        if active is None:  # the clocks first: a mask of another batch raises before anything is stepped
            _rollout.tick(self.step_count, self.clock_s, self.task.timestep_s, self._everyone)
            self._sync_k = None if self._sync_k is None else self._sync_k + 1
        else:
            _rollout.tick(self.step_count, self.clock_s, self.task.timestep_s, active)
            self._sync_k = None
        failed = self.stepper.step(active)
        if failed is not None:
            self._flag(failed)
        self._cached = None

    def run(self, n_steps: int | None = None, *, lock: threading.Lock | None = None,
            stop: threading.Event | None = None) -> None:
        """Start every simulation, then control and advance ``n_steps`` times (default the longest
        run of the task) and control once more at the end, with MuJoCo's timers stopped
        (:func:`~.timers.timers_stopped`).

        Args:
            lock: Held around each control (the numpy part), released while stepping, so that two
                rollouts driven from two threads overlap one's numpy with the other's stepping.
            stop: Return early once it is set (checked under ``lock``).

        Raises:
            UsageError: For an ``n_steps`` that is not an integer in 0 .. :data:`~.task.MAX_STEPS`.
        """
        with timers_stopped():  # nothing here reads mjData.timer: MuJoCo's own clock would cost a fifth of a step
            self.start()
            n = int(self.n_steps.max()) if n_steps is None else check_int_in("n_steps", n_steps, 0, MAX_STEPS)
            guard = lock or contextlib.nullcontext()
            for _ in range(n):
                with guard:
                    if stop is not None and stop.is_set():
                        return
                    self.control()
                self.advance()
            with guard:
                self.control()


def _check_pairing(stepper: Stepper, task, policy, seeds, rngs) -> None:
    """Raise :class:`UsageError` unless the stepper, the task, the policy and the generators fit together."""
    b = stepper.batch_size
    if not callable(policy):
        raise UsageError(f"the policy must be a controller or an action policy (callable), got {type(policy).__name__}")
    robot = getattr(policy, "robot", None)
    if robot is not None:
        check_same_arm(robot, stepper.model, "policy", "build it on the stepper's robot")
    task.check_robot(stepper.robot)
    if task.batch_size != b:
        raise UsageError(f"the task serves {task.batch_size} simulations, the stepper steps {b}")
    if task.timestep_s != stepper.model.opt.timestep:
        raise UsageError(f"the task's timestep {task.timestep_s} s is not the model's {stepper.model.opt.timestep} s")
    for name, given in (("seeds", seeds), ("rngs", rngs)):
        if given is not None and len(given) != b:
            raise UsageError(f"{name} must have one entry per simulation ({b}), got {len(given)}")


def _member_ids(ids, batch: int) -> NDArray:
    """``ids`` as int64 indices of simulations, distinct and increasing, or :class:`UsageError` (a bool mask
    would read as indices 0 and 1)."""
    arr = np.asarray(ids)
    if arr.ndim != 1 or not (arr.dtype.kind in "iu" or arr.size == 0):
        raise UsageError(f"ids must be a 1-D array of simulation indices (not a mask), got {arr.dtype} {arr.shape}")
    arr = arr.astype(np.int64)
    if arr.size and (arr[0] < 0 or arr[-1] >= batch or np.any(np.diff(arr) <= 0)):
        raise UsageError(f"ids must be distinct indices in 0 .. {batch - 1}, in increasing order, got {arr.tolist()}")
    return arr
