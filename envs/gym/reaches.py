"""The tasks of ``Arm4DOF-v1``: the paper's reach, or random reachable reaches, and the goal features.

``task="paper"`` is the reach of eqs 90-91 (x0 = (1, 1, 1) m, xk = (1.2, 0.6, 1.1) m, T = 1 s,
b = (0, 2, -1) m). ``task="random"`` draws, from the episode's generator, in this order:

* start angles q0 ~ U[-1, 1] rad per joint (on a limited joint, U over the part of [-1, 1] inside
  its range, or over the range where they do not meet), and x0 = the tip at q0 (so x0 is reachable
  and the start needs no inverse kinematics);
* an end pose qk = q0 + U[-0.5, 0.5] rad per joint and xk = the tip at qk (so xk is reachable),
  q0 and qk drawn again (at most 100 times) until |xk - x0| is in [0.1, 0.5] m and every point
  of the segment x0-xk, at 11 samples, lies between 0.7 and 2.1 m from the shoulder (inside
  the 0.41-2.41 m shell, away from its stretched and folded edges) and qk is inside the joint ranges;
* the duration T ~ U[0.5, 1.5] s.

Random reaches use eq 90 with b = 0 (only alpha(t) of eq 91): they start and end at rest.
The goal features appended to v1's observation let one policy serve every reach:
x_ref(t) - x (3, [m]), xk - x (3, [m]) and the phase min(t / T, 1) (1, [-]).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from arm4dof.controllers.limits import JointLimits
from arm4dof.controllers.robot import Robot
from arm4dof.envs.core.trajectory import PAPER_BUMP_M
from arm4dof.errors import UsageError

__all__ = ["TASKS", "GOAL_FEATURES", "RandomReaches", "task_bump_m", "goal_features"]

#: Task names of ``Arm4DOF-v1``.
TASKS = ("paper", "random")
#: Names and sizes of the goal features appended to the observation, in order.
GOAL_FEATURES = (("x_ref_minus_tip_m", 3), ("goal_minus_tip_m", 3), ("phase", 1))


def task_bump_m(task: str) -> tuple[float, float, float]:
    """The b of eq 90 for a task: the paper's (0, 2, -1) m, or 0 for random reaches."""
    if task not in TASKS:
        raise UsageError(f"task must be one of {TASKS}, got {task!r}")
    return PAPER_BUMP_M if task == "paper" else (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class RandomReaches:
    """The ranges of ``task="random"`` (see the module docstring).

    Attributes:
        q_range_rad: Bound of the uniform start angles [rad]. dq_range_rad: Bound of the uniform joint
            offset of the end pose [rad]. distance_m: Range of |xk - x0| [m].
        duration_s: Range of T [s]. shell_m: Allowed distances of the path from the shoulder [m].
    """

    q_range_rad: float = 1.0
    dq_range_rad: float = 0.5
    distance_m: tuple[float, float] = (0.1, 0.5)
    duration_s: tuple[float, float] = (0.5, 1.5)
    shell_m: tuple[float, float] = (0.7, 2.1)

    @staticmethod
    def _tip(robot: Robot, scratch: mujoco.MjData, q: NDArray) -> NDArray:
        scratch.qpos[:] = q
        mujoco.mj_kinematics(robot.model, scratch)
        return scratch.site_xpos[robot.site_id].copy()

    def draw(self, robot: Robot, scratch: mujoco.MjData, rng: np.random.Generator) -> dict:
        """One reach as ``reset`` options: ``q0_rad``, ``start_m``, ``end_m``, ``duration_s``."""
        q0, _, x0, xk = self.draw_poses(robot, scratch, rng)
        return {"q0_rad": q0, "start_m": x0, "end_m": xk, "duration_s": float(rng.uniform(*self.duration_s))}

    def draw_poses(self, robot: Robot, scratch: mujoco.MjData, rng: np.random.Generator
                   ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """The start and end angles q0, qk [rad] and tips x0, xk [m] of one reach: the first draw whose
        distance and path fit, with q0 and qk inside the joint ranges of a limited joint."""
        m = robot.model
        low, high, range_low, range_high = self._angle_bounds(m)
        for _ in range(100):
            q0 = rng.uniform(low, high, m.nq)
            qk = q0 + rng.uniform(-self.dq_range_rad, self.dq_range_rad, m.nq)
            x0, xk = (self._tip(robot, scratch, q) for q in (q0, qk))
            path = x0 + np.linspace(0.0, 1.0, 11)[:, None] * (xk - x0)
            r = np.linalg.norm(path - robot.base_m, axis=1)
            d = np.linalg.norm(xk - x0)
            inside = np.all((range_low <= qk) & (qk <= range_high))
            if (inside and self.distance_m[0] <= d <= self.distance_m[1] and r.min() >= self.shell_m[0]
                    and r.max() <= self.shell_m[1]):
                return q0, qk, x0, xk
        raise UsageError("no random reach inside the shell in 100 draws: check the ranges")

    def _angle_bounds(self, model: mujoco.MjModel) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Bounds of the uniform q0 (+-``q_range_rad`` cut to the joint's range where it is limited; the
        whole range where the two do not meet) and the ranges themselves (+-inf where unlimited), ``(nq,)``."""
        n = model.nq
        if n != model.nv:  # ball or free joints: angles are not one number per joint, no range applies
            return np.full(n, -self.q_range_rad), np.full(n, self.q_range_rad), np.full(n, -np.inf), np.full(n, np.inf)
        limits = JointLimits.of_model(model)
        low = np.maximum(-self.q_range_rad, limits.low_rad)
        high = np.minimum(self.q_range_rad, limits.high_rad)
        apart = low > high
        low, high = np.where(apart, limits.low_rad, low), np.where(apart, limits.high_rad, high)
        return low, high, limits.low_rad, limits.high_rad


def goal_features(tip_m: NDArray, x_ref_m: NDArray, end_m: NDArray, time_s: NDArray, duration_s: NDArray) -> NDArray:
    """``(B, 7)``: x_ref - x [m], xk - x [m], min(t / T, 1) [-] (:data:`GOAL_FEATURES`)."""
    phase = np.minimum(time_s / duration_s, 1.0)[:, None]
    return np.concatenate([x_ref_m - tip_m, end_m - tip_m, phase], axis=1)
