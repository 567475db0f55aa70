"""Play a joint trajectory back through the motors: feed-forward torque plus joint and tip feedback.

The trajectory is a C^2 piecewise cubic (:class:`JointSpline`): on [t_k, t_k+1] the jerk is constant,
so q, qd and qdd at the knots define it. A whole-reach optimum (``arm4dof optimal``) is one. The
controller is the control step every criterion shares (:mod:`.base`), with the spline as its
resolved joint reference::

    qd_r'  = qd_r(t - h/2) + J^+ k_x (x_ref - x)
    qdd_r' = qdd_r(t) + J^+ (k_d (xd_ref(t - h/2) - xd) + k_p (x_ref - x))   (the tip feedback of the criteria)
    qdd* = qdd_r' + k_v (qd_r' - qd) + k_q (q_r(t) - q)
    Q_u  = (M + h D) qdd* + qfrc_bias - qfrc_passive           (eq 53; = the trajectory's torque when on it)
    Q_u  --motor inversion--> voltages                         (eqs 9-11)

qd_r is compared at t - h/2 because MuJoCo's ``qvel`` at t is the mean velocity of the step that
ended at t (:func:`~.reference.lagged_velocity`, as the criteria lag xd_ref). Past the last knot the reference
holds the last knot's position at rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .base import Controller, Resolution, check_gain
from .errors import ControllerInputError, check_finite
from .feedback import task_commands
from .reference import Reference, lagged_velocity
from .robot import Robot
from .state import State

__all__ = ["JointSpline", "PlaybackController"]


@dataclass(frozen=True)
class JointSpline:
    """Knots of a C^2 piecewise-cubic joint path: ``time_s`` (K + 1,) increasing, ``q_rad``, ``qd_rad_s``,
    ``qdd_rad_s2`` (K + 1, n); the jerk on interval k is (qdd_k+1 - qdd_k) / (t_k+1 - t_k).

    Raises:
        ControllerInputError: On non-finite knots, mismatched shapes or times that do not increase.
    """

    time_s: NDArray
    q_rad: NDArray
    qd_rad_s: NDArray
    qdd_rad_s2: NDArray

    def __post_init__(self) -> None:
        t = check_finite("time_s", self.time_s)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ControllerInputError("time_s must be at least two increasing knot times [s]")
        for name in ("q_rad", "qd_rad_s", "qdd_rad_s2"):
            value = check_finite(name, getattr(self, name))
            if value.shape != (t.size, np.shape(self.q_rad)[-1]):
                raise ControllerInputError(f"{name} must have shape ({t.size}, n), got {value.shape}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "time_s", t)

    @classmethod
    def of_free_knots(cls, time_s: ArrayLike, q0_rad: ArrayLike, qd0_rad_s: ArrayLike, qdd_rad_s2: ArrayLike) -> "JointSpline":
        """The spline from its free numbers: q and qd at the first knot ``(n,)`` and qdd at every knot
        ``(K + 1, n)``; the other knots' q and qd follow by integrating each interval's constant jerk."""
        t, qdd = np.asarray(time_s, dtype=float), np.asarray(qdd_rad_s2, dtype=float)
        q, qd = [np.asarray(q0_rad, dtype=float)], [np.asarray(qd0_rad_s, dtype=float)]
        for k, dt in enumerate(np.diff(t)):
            q.append(q[-1] + dt * qd[-1] + dt**2 * (2 * qdd[k] + qdd[k + 1]) / 6)
            qd.append(qd[-1] + dt * (qdd[k] + qdd[k + 1]) / 2)
        return cls(t, np.array(q), np.array(qd), qdd)

    @classmethod
    def fit(cls, knots_s: ArrayLike, time_s: ArrayLike, q_rad: ArrayLike) -> "JointSpline":
        """The spline on ``knots_s`` closest in least squares to samples ``q_rad`` ``(S, n)`` at ``time_s``:
        linear in its free numbers (:meth:`of_free_knots`), so one ``lstsq`` over their basis."""
        t, q = np.asarray(knots_s, dtype=float), np.asarray(q_rad, dtype=float)
        free = t.size + 2
        basis = np.empty((np.size(time_s), free))
        for j in range(free):
            unit = np.zeros(free)
            unit[j] = 1.0
            basis[:, j] = cls.of_free_knots(t, unit[:1], unit[1:2], unit[2:, None])(time_s)[0][:, 0]
        coef = np.linalg.lstsq(basis, q, rcond=None)[0]
        return cls.of_free_knots(t, coef[0], coef[1], coef[2:])

    @property
    def n_joints(self) -> int:
        return self.q_rad.shape[1]

    def _locate(self, t_s: ArrayLike) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Times as an array, each one's interval k, its offset in the interval [s] and the jerk there."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        knots = self.time_s
        k = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, knots.size - 2)
        s = (np.clip(t, knots[0], knots[-1]) - knots[k])[:, None]
        return t, k, s, (self.qdd_rad_s2[k + 1] - self.qdd_rad_s2[k]) / (knots[k + 1] - knots[k])[:, None]

    def jerk_rad_s3(self, t_s: ArrayLike) -> NDArray:
        """d^3 q/dt^3 at times ``t_s`` ``(B,)`` [rad/s^3], ``(B, n)``: the interval's constant (the later
        interval's at a knot), 0 outside the knots' span."""
        t, _, _, jerk = self._locate(t_s)
        return np.where(((t < self.time_s[0]) | (t > self.time_s[-1]))[:, None], 0.0, jerk)

    def __call__(self, t_s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """(q, qd, qdd) at times ``t_s`` ``(B,)``, each ``(B, n)``; held at rest outside the knots' span."""
        t, k, s, jerk = self._locate(t_s)
        knots = self.time_s
        q0, qd0, qdd0 = self.q_rad[k], self.qd_rad_s[k], self.qdd_rad_s2[k]
        q = q0 + s * qd0 + s * s / 2 * qdd0 + s**3 / 6 * jerk
        qd = qd0 + s * qdd0 + s * s / 2 * jerk
        qdd = qdd0 + s * jerk
        outside = ((t < knots[0]) | (t > knots[-1]))[:, None]
        return q, np.where(outside, 0.0, qd), np.where(outside, 0.0, qdd)


class PlaybackController(Controller):
    """Follow a :class:`JointSpline` with eq 53, the joint gains of :class:`Controller` (k_q, k_v) and the
    tip gains of the criteria (k_x, k_p, k_d; default 0), so it can close the loop as a criterion's run does.

    Args:
        robot: The arm.
        trajectory: The joint path, as many joints as the arm (or its knots as :meth:`options` lists them).
        source: What the trajectory is, for the record (e.g. ``"arm4dof optimal: jerk, N = 100"``).
        kx: Tip position gain at the velocity level [1/s]. kp: Tip position gain [1/s^2]. kd: Tip velocity gain [1/s].
        **kwargs: Gains and damping options of :class:`~arm4dof.controllers.base.Controller`.

    Raises:
        ControllerInputError: On a trajectory for another number of joints, or a bad gain.
    """

    name = "playback"

    def __init__(self, robot: Robot, *, trajectory: JointSpline | dict, source: str = "", kx: float = 0.0,
                 kp: float = 0.0, kd: float = 0.0, **kwargs) -> None:
        super().__init__(robot, **kwargs)
        self.kx, self.kp, self.kd = check_gain("kx", kx), check_gain("kp", kp), check_gain("kd", kd)
        if isinstance(trajectory, dict):
            try:
                trajectory = JointSpline(**trajectory)
            except TypeError as exc:
                raise ControllerInputError(f"trajectory needs time_s, q_rad, qd_rad_s, qdd_rad_s2: {exc}") from None
        if not isinstance(trajectory, JointSpline) or trajectory.n_joints != robot.nv:
            raise ControllerInputError(f"trajectory must be a JointSpline of {robot.nv} joints")
        self.trajectory, self.source = trajectory, str(source)

    def options(self) -> dict[str, Any]:
        """:meth:`Controller.options` plus ``source`` and the trajectory's knots (``trajectory``: times [s]
        and q, qd, qdd [rad, rad/s, rad/s^2] as lists), which rebuild it."""
        tr = self.trajectory
        return {**super().options(), "kx": self.kx, "kp": self.kp, "kd": self.kd, "source": self.source,
                "trajectory": {"time_s": tr.time_s.tolist(), "q_rad": tr.q_rad.tolist(),
                               "qd_rad_s": tr.qd_rad_s.tolist(), "qdd_rad_s2": tr.qdd_rad_s2.tolist()}}

    def start_velocity(self, state: State, ref: Reference) -> np.ndarray:
        """The trajectory's qd(t0 - h/2) = qd_0 - (h/2) qdd_0, for every batch member: ``qvel`` at t0 is
        the mean velocity of the step before it, as the criteria's start from xd_ref(-h/2)."""
        tr, h = self.trajectory, self.robot.timestep_s
        return np.broadcast_to(lagged_velocity(tr.qd_rad_s[0], tr.qdd_rad_s2[0], h), state.qd.shape).copy()

    def resolve(self, state: State, ref: Reference) -> Resolution:
        """The spline at each member's time: (q_r(t), qd_r(t - h/2), qdd_r(t)) with the tip feedback mapped to
        the joints (module docstring), tracked with (k_q, k_v)."""
        h = self.robot.timestep_s
        q, qd, qdd = self.trajectory(state.time_s)
        qd = lagged_velocity(qd, qdd, h)  # qd_r(t - h/2), as the criteria lag xd_ref
        if self.kx or self.kp or self.kd:
            xd_fb, xdd_fb = task_commands(state, ref, h, kx=self.kx, kd=self.kd, kp=self.kp)
            xd_ff, xdd_ff = task_commands(state, ref, h)  # the reference alone: what the gains add is the rest
            system = self.pinv.prepare(state.jac, np.eye(self.robot.nv))
            qd = qd + system.solve(xd_fb - xd_ff).x
            qdd = qdd + system.solve(xdd_fb - xdd_ff).x
        zero = np.zeros(state.batch_size)
        return Resolution(q_rad=q, qd_rad_s=qd, qdd_rad_s2=qdd, criterion=zero, damping=zero, track_joint=True)
