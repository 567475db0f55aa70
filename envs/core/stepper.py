"""Steppers: the only code that advances MuJoCo, for one ``MjData`` or a ``mujoco.batch.Batch``.

Both keep one invariant: between calls, the position- and velocity-dependent fields
(M, J through ``cdof``, ``qfrc_bias``, ``site_xpos``, ...) describe the current state, so
the controller never reads kinematics one step old. Both expose the same fields, the
``(B, ...)`` arrays of :data:`~arm4dof.controllers.state.BATCH_FIELDS`, to the one
:meth:`State.from_batch <arm4dof.controllers.state.State.from_batch>` builder:

* :class:`DataStepper` (B = 1): a step is ``mj_step2`` then ``mj_step1``; its fields are
  ``(1, ...)`` views of the ``MjData`` arrays.
* :class:`BatchStepper` (any B): a step is ``Batch.step(stage=mjSTAGE_VEL)`` on a persistent
  batch, which is the same computation, bit for bit, on C threads; its fields are the
  batch's bound arrays.
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import batch as mjbatch
from numpy.typing import NDArray

from arm4dof.controllers.errors import is_int
from arm4dof.controllers.robot import Robot
from arm4dof.controllers.state import BATCH_FIELDS, State
from arm4dof.errors import UsageError

from .memory import check_count
from .same_arm import check_same_arm

__all__ = ["BYTES_PER_SIMULATION", "Stepper", "DataStepper", "BatchStepper"]

#: Memory of one simulation of a :class:`BatchStepper` [bytes]. Measured: 173 kB of RSS per simulation after
#: ``Batch.forward`` of 20000 simulations of the 4-DOF arm (its ``MjData`` buffer 8 kB, the rest the batch's
#: per-simulation arena pages); rounded up.
BYTES_PER_SIMULATION = 200_000

_VEL = mujoco.mjtStage.mjSTAGE_VEL
_NO_WARNINGS = np.zeros(0, dtype=np.int64)


class Stepper:
    """What a rollout needs from a simulation of B arms.

    Attributes:
        model: The compiled model; robot: its :class:`Robot`; batch_size: B.
        fields: ``{name: (B, ...) array}`` for every name in ``BATCH_FIELDS``, live.
        ctrl: The ``(B, nu)`` control array the next step applies [V], live.
        warnings: MuJoCo's warning counters, ``(B, mjNWARNING)``, live (reset with the simulation).
    """

    model: mujoco.MjModel
    robot: Robot
    batch_size: int
    fields: dict[str, NDArray]
    ctrl: NDArray
    warnings: NDArray

    def state(self) -> State:
        """The :class:`State` of every simulation now (a copy)."""
        return State.with_health(self.robot, self._arrays, self.warnings, _NO_WARNINGS)[0]

    def state_and_health(self, columns: NDArray) -> tuple[State, bool, int]:
        """:meth:`state` and, from the same pass, whether every q, qd and current is finite and the
        sum of ``warnings[:, columns]``."""
        return State.with_health(self.robot, self._arrays, self.warnings, columns)

    def _keep_fields(self) -> None:
        """Keep the live fields also as a tuple in ``BATCH_FIELDS`` order, the state builder's input."""
        self._arrays = tuple(self.fields[name] for name in BATCH_FIELDS)

    def set_state(self, ids: NDArray, qpos: NDArray, qvel: NDArray, act: NDArray | None = None) -> None:
        """Reset simulations ``ids`` (time 0) to ``qpos``, ``qvel`` ``(len(ids), n)`` and the activations
        ``act`` (the motor currents; default 0), and make their derived fields current."""
        raise NotImplementedError

    def reset(self, ids: NDArray, time_s: NDArray) -> None:
        """Reset simulations ``ids`` to the model's reference state at their clocks ``time_s`` [s]
        (a finite state after a divergence, on the same clock as the rest of the run)."""
        raise NotImplementedError

    def step(self, active: NDArray | None = None) -> NDArray | None:
        """Advance the simulations (those in the bool mask ``active``; default all) by one timestep.

        Returns:
            A ``(B,)`` bool mask of the simulations MuJoCo itself reported as failed, or None if none did.
        """
        raise NotImplementedError


def _robot_of(model: mujoco.MjModel, robot: Robot | None) -> Robot:
    """``robot``, or one built for ``model`` when None; :class:`UsageError` for a robot that does not stand for
    ``model`` (:func:`~.same_arm.check_same_arm`: the state kernel reads at its indices)."""
    if robot is None:
        return Robot(model)
    if not isinstance(robot, Robot):
        raise UsageError(f"robot must be an arm4dof.controllers.Robot of the model, got {type(robot).__name__}")
    check_same_arm(robot, model, "robot", "build it as Robot(model) of the stepped model")
    return robot


class DataStepper(Stepper):
    """One arm on one ``MjData`` (B = 1).

    Args:
        model: The compiled model.
        robot: Its :class:`Robot` (built here when omitted).

    Raises:
        UsageError: For a ``robot`` of another model.
    """

    def __init__(self, model: mujoco.MjModel, robot: Robot | None = None) -> None:
        self.model, self.robot, self.batch_size = model, _robot_of(model, robot), 1
        self.data = mujoco.MjData(model)
        self._time = np.zeros(1)  # MjData.time is a Python float: mirrored into an array after each call
        self.fields = {name: self._time if name == "time" else getattr(self.data, name)[None]
                       for name in BATCH_FIELDS}
        self.ctrl = self.data.ctrl[None]
        self.warnings = self.data.warning.number[None]
        self._keep_fields()
        mujoco.mj_forward(model, self.data)

    def set_state(self, ids: NDArray, qpos: NDArray, qvel: NDArray, act: NDArray | None = None) -> None:
        """Reset the data, set ``qpos``, ``qvel`` (and ``act``) and run ``mj_forward``."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = np.asarray(qpos).reshape(m.nq), np.asarray(qvel).reshape(m.nv)
        if act is not None:
            d.act[:] = np.asarray(act).reshape(m.na)
        mujoco.mj_forward(m, d)
        self._time[0] = d.time

    def reset(self, ids: NDArray, time_s: NDArray) -> None:
        """``mj_resetData``, the clock, ``mj_forward``."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.time = float(np.asarray(time_s).reshape(-1)[0])
        mujoco.mj_forward(self.model, self.data)
        self._time[0] = self.data.time

    def step(self, active: NDArray | None = None) -> None:
        """``mj_step2`` (actuation, acceleration, integration) then ``mj_step1`` (the new state's
        position and velocity stages); nothing happens where ``active`` is False. MuJoCo resets a
        failing ``MjData`` itself and warns, so nothing is reported here."""
        if active is None or active[0]:
            mujoco.mj_step2(self.model, self.data)
            mujoco.mj_step1(self.model, self.data)
            self._time[0] = self.data.time


class BatchStepper(Stepper):
    """B arms on one persistent ``mujoco.batch.Batch``.

    Args:
        model: The compiled model.
        batch_size: Number of simulations B >= 1.
        nthread: C threads of the batch; 0 uses every CPU.
        robot: Its :class:`Robot` (built here when omitted).

    Raises:
        UsageError: For a ``batch_size`` that is not an integer >= 1, or whose batch (at
            :data:`BYTES_PER_SIMULATION` each) would not fit in the memory available, before allocating it;
            for an ``nthread`` that is not an integer (``int()`` would truncate 2.5 and fail untyped on NaN);
            for a ``robot`` of another model.
    """

    def __init__(self, model: mujoco.MjModel, batch_size: int, *, nthread: int = 0,
                 robot: Robot | None = None) -> None:
        if not is_int(nthread):
            raise UsageError(f"nthread must be an integer (0: every CPU), got {nthread!r}")
        self.robot = _robot_of(model, robot)
        self.model, self.batch_size = model, check_count(batch_size, "batch_size", BYTES_PER_SIMULATION, "simulations")
        self.batch = mjbatch.Batch(model, self.batch_size, int(nthread), persistent=True)
        self.fields = {name: self.batch.bind(name) for name in BATCH_FIELDS}  # before the first call
        self.ctrl = self.batch.bind("ctrl")
        self.warnings = self.batch.warning[:, :, 1]
        self._keep_fields()
        self.batch.forward()

    def set_state(self, ids: NDArray, qpos: NDArray, qvel: NDArray, act: NDArray | None = None) -> None:
        """``Batch.reset`` of ``ids``, then their ``qpos``, ``qvel`` (and ``act``) and ``Batch.forward``."""
        ids = np.asarray(ids, dtype=np.int64)
        if ids.size == 0:
            return
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.fields["qpos"][ids], self.fields["qvel"][ids] = qpos, qvel
        if act is not None:
            self.fields["act"][ids] = act
        self.batch.forward(ids)

    def reset(self, ids: NDArray, time_s: NDArray) -> None:
        """``Batch.reset`` of ``ids``, their clocks, ``Batch.forward``."""
        ids = np.asarray(ids, dtype=np.int64)
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.fields["time"][ids] = time_s
        self.batch.forward(ids)

    def step(self, active: NDArray | None = None) -> NDArray | None:
        """``Batch.step(active, stage=mjSTAGE_VEL)``; a ``SimulationError`` marks its ids as failed."""
        try:
            self.batch.step(None if active is None else np.flatnonzero(active), stage=_VEL)
        except mjbatch.SimulationError as exc:
            failed = np.zeros(self.batch_size, dtype=bool)
            failed[np.asarray(exc.ids, dtype=np.int64)] = True
            return failed
        return None
