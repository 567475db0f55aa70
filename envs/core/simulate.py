"""Closed-loop simulation of one arm on one ``MjData``: the loop behind ``arm4dof run``.

The loop owns time and stepping; the controller owns the math. One step::

    mj_step1 -> State.from_data -> controller(state, reference(t)) -> data.ctrl = voltages -> mj_step2

``mj_step1`` makes the position and velocity stages current at the state the
step starts from, so the controller never reads kinematics one step old, at
no extra cost over ``mj_step``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np
from numpy.typing import NDArray

from arm4dof.controllers.base import ControlResult, Controller, Reference
from arm4dof.controllers.state import State

from arm4dof.envs.core.trajectory import HumanLikeReach

__all__ = ["Rollout", "consistent_start", "simulate"]


@dataclass
class Rollout:
    """Per-step log of a closed-loop run; every array has a leading time axis of K steps."""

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
    extra: dict = field(default_factory=dict)

    @property
    def tip_error_m(self) -> NDArray:
        """|x_ref - x| per step [m]."""
        return np.linalg.norm(self.ref_m - self.tip_m, axis=-1)

    @property
    def electrical_energy_j(self) -> float:
        """Integral of sum u i dt over the run [J] (eq 9's input power)."""
        dt = np.diff(self.time_s, append=self.time_s[-1] + (self.time_s[1] - self.time_s[0]))
        return float(np.sum(np.sum(self.voltage_v * self.current_a, axis=-1) * dt))


def consistent_start(controller: Controller, data: mujoco.MjData, ref: Reference) -> None:
    """Set qd(0) to the velocity the controller resolves for xd_ref(0) (eq 50 or eq 19).

    The reach of eq 90 starts with a non-zero velocity (beta'(0) = 1/T); starting
    at rest would open a tip error of xd(0) dt in the first step alone.
    """
    m = controller.robot.model
    mujoco.mj_forward(m, data)
    state = State.from_data(controller.robot, data)
    data.qvel[:] = controller.start_velocity(state, ref)[0]
    mujoco.mj_forward(m, data)


def simulate(controller: Controller, data: mujoco.MjData, *, reach: HumanLikeReach, duration_s: float,
             on_step: Callable[[State, ControlResult], None] | None = None) -> Rollout:
    """Run the closed loop for ``duration_s`` from the state in ``data``.

    Args:
        controller: Any criterion.
        data: MjData at the initial state (its model is ``controller.robot.model``).
        reach: The task-space reference.
        duration_s: Simulated time [s].
        on_step: Optional callback after each control step (state before the step, result).
    """
    robot, m = controller.robot, controller.robot.model
    steps = int(round(duration_s / m.opt.timestep))
    log: dict[str, list] = {k: [] for k in Rollout.__dataclass_fields__ if k != "extra"}
    for _ in range(steps):
        mujoco.mj_step1(m, data)
        state = State.from_data(robot, data)
        x, xd, xdd = reach(data.time)
        res = controller(state, Reference(x[None], xd[None], xdd[None]))
        for k, v in (("time_s", state.time_s), ("q_rad", state.q), ("qd_rad_s", state.qd),
                     ("tip_m", state.tip_m), ("ref_m", x[None]), ("voltage_v", res.voltage_v),
                     ("torque_nm", res.torque_nm), ("criterion", res.criterion),
                     ("damping", res.damping), ("saturated", res.saturated)):
            log[k].append(v[0])
        data.ctrl[:] = res.voltage_v[0]
        mujoco.mj_step2(m, data)
        log["current_a"].append(robot.currents(data.act[None])[0] if m.na else
                                res.torque_nm[0] / (robot.gear * robot.motorconst))
        if on_step is not None:
            on_step(state, res)
    mujoco.mj_forward(m, data)
    return Rollout(**{k: np.array(v) for k, v in log.items()})
