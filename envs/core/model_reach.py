"""The reach a model gets unless told, and the check that its end point can be reached.

The paper's arm keeps eq 90. Any other model reaches from the site at its first keyframe (q = 0
without one) 0.2 m along (1, 1, -1)/sqrt(3) (or, where that end point is out of reach, along the
next direction of :func:`default_end`), in T = 1 s, with eq 91's timing alpha(t) and no bump
(b = 0 in eq 90, so it starts and ends at rest). The result is the keywords of the one reach
representation, :class:`~.task.ReachTask`.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from arm4dof.controllers.robot import Robot
from arm4dof.errors import UsageError

from .start import UnreachableTargetError, beyond_reach_text, outside_ranges, solve_ik
from .trajectory import PAPER_BUMP_M, PAPER_END_M, PAPER_START_M, _vec3

__all__ = ["DEFAULT_REACH_M", "DEFAULT_REACH_DIRECTION", "START_INSIDE", "default_end", "inside_start", "require_inside",
           "model_reach", "require_reachable"]

#: Length [m] and direction of a model's default reach when it is not the paper's arm (:func:`model_reach`).
DEFAULT_REACH_M = 0.2
DEFAULT_REACH_DIRECTION = (1.0 / np.sqrt(3.0), 1.0 / np.sqrt(3.0), -1.0 / np.sqrt(3.0))
#: Fraction of each joint's range [1] that the paper arm's start keeps from its limits when it has them.
START_INSIDE = 0.05


def require_reachable(robot: Robot, end_m: ArrayLike) -> None:
    """Refuse an end point that no q reaches (:meth:`Robot.out_of_reach`).

    Raises:
        UnreachableTargetError: Naming the point, its distance from the base and the shell the site can reach.
    """
    end = np.asarray(end_m, dtype=float).reshape(3)
    beyond = beyond_reach_text(robot, end)
    if beyond is not None:
        raise UnreachableTargetError(f"end point {end.tolist()} m is out of reach: {beyond}")


def require_inside(robot: Robot, q_rad: np.ndarray, what: str) -> None:
    """Refuse a start pose outside a joint range (the limit handling cannot bring it back inside).

    Raises:
        UnreachableTargetError: Naming the joint, its position and its range (rad, or m for a slide joint).
    """
    lim, outside = robot.limits, outside_ranges(robot, q_rad)
    if outside.any():
        j = int(np.flatnonzero(outside)[0])
        joint = robot.model.joint(int(robot.model.dof_jntid[j]))
        unit = "m" if int(joint.type[0]) == mujoco.mjtJoint.mjJNT_SLIDE else "rad"  # a slide's range is a length
        raise UnreachableTargetError(
            f"{what} puts joint {joint.name!r} at {q_rad[j]:.4g} {unit}, outside its range [{lim.low_rad[j]:.4g}, "
            f"{lim.high_rad[j]:.4g}] {unit}: give a start inside the joint limits")


def inside_start(robot: Robot, x0_m: np.ndarray, step_rad: float = 0.02, max_steps: int = 500) -> np.ndarray:
    """A q with the tip at ``x0_m`` whose least margin to a limit is at least :data:`START_INSIDE` of that
    joint's range: from the IK solution of ``qpos0``, steps of ``step_rad`` along the self-motion (J's
    null direction, each step projected back onto x0 by IK), in the direction that raises the least
    margin, until it is reached. For the paper's arm with the human ranges, eq 90's q = 0 lies on q2's
    external-rotation limit, and q2 grows (about quadratically) either way along the self-motion.

    Raises:
        UnreachableTargetError: If no such pose lies within ``max_steps`` steps.
    """
    from arm4dof.controllers.limits import limit_margin_rad

    m, data, lim = robot.model, mujoco.MjData(robot.model), robot.limits
    need = START_INSIDE * np.where(lim.limited, lim.high_rad - lim.low_rad, np.inf)
    jac = np.zeros((3, m.nv))
    q, direction = solve_ik(robot, data, x0_m), None
    for _ in range(max_steps):
        if (np.minimum(q - lim.low_rad, lim.high_rad - q) >= need).all():
            return q
        data.qpos[:] = q
        mujoco.mj_fwdPosition(m, data)
        mujoco.mj_jacSite(m, data, jac, None, robot.site_id)
        null = np.linalg.svd(jac)[2][-1]
        if direction is None:
            ahead = [solve_ik(robot, data, x0_m, seed_rad=q + s * step_rad * null) for s in (1.0, -1.0)]
            direction = null if limit_margin_rad(lim, ahead[0][None])[0] >= limit_margin_rad(lim, ahead[1][None])[0] \
                else -null
        null = null if null @ direction >= 0 else -null
        direction = null
        q = solve_ik(robot, data, x0_m, seed_rad=q + step_rad * null)
    raise UnreachableTargetError(f"no start at {np.round(x0_m, 6).tolist()} m lies {START_INSIDE:g} of each range "
                                 f"inside the joint limits within {max_steps} self-motion steps")


def default_end(robot: Robot, seed_rad: np.ndarray) -> np.ndarray:
    """A model's default end point [m]: :data:`DEFAULT_REACH_M` from the site at ``seed_rad`` along the first of
    these directions whose end point inverse kinematics reaches from ``seed_rad`` with every joint inside its
    range: :data:`DEFAULT_REACH_DIRECTION` d; where J there does not span d, d's part in the directions the tip
    can move in (the span of J, a planar arm's plane), normalised, and its opposite; -d. If none is reached at
    all, d's end point, which a run's end point check (:func:`require_reachable`) then judges.

    Raises:
        UnreachableTargetError: If the only ends reached need angles outside the joint ranges (naming the first).
    """
    m, data = robot.model, mujoco.MjData(robot.model)
    data.qpos[:] = seed_rad
    mujoco.mj_fwdPosition(m, data)
    tip, jac = data.site_xpos[robot.site_id].copy(), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, data, jac, None, robot.site_id)
    u, sv, _ = np.linalg.svd(jac, full_matrices=False)  # u (3, min(3, nv)): one column per singular value
    span = u[:, sv > 1e-9 * max(float(sv.max()), 1e-300)]
    d = np.asarray(DEFAULT_REACH_DIRECTION)
    moved = span @ (span.T @ d)
    tried = [d, -d]
    if np.linalg.norm(moved - d) > 1e-9 and np.linalg.norm(moved) > 1e-9:  # J does not span d's direction
        tried[1:1] = [moved / np.linalg.norm(moved), -moved / np.linalg.norm(moved)]
    outside = None  # the first end reached only with angles outside the ranges
    for direction in tried:
        end = tip + DEFAULT_REACH_M * direction
        try:
            q = solve_ik(robot, data, end, seed_rad=seed_rad)  # tip and J are copied out of data already
        except UnreachableTargetError:
            continue
        if not outside_ranges(robot, q).any():
            return end
        outside = end if outside is None else outside
    if outside is not None:
        raise UnreachableTargetError(
            f"no default end point {DEFAULT_REACH_M} m from the start is reached with the joints inside their ranges "
            f"(the tip reaches {np.round(outside, 6).tolist()} m only outside them): give an end point")
    return tip + DEFAULT_REACH_M * d


def model_reach(robot: Robot, *, paper: bool, start_m: ArrayLike | None = None, end_m: ArrayLike | None = None,
                duration_s: float | None = None, bump_m: ArrayLike | None = None) -> dict:
    """The :class:`ReachTask` keywords (``start_m``, ``end_m``, ``duration_s``, ``bump_m``, ``q0_rad``) of a
    model's reach; each one given replaces its default.

    The paper's arm (``paper``): eq 90, x0 = (1, 1, 1) m, xk = (1.2, 0.6, 1.1) m, b = (0, 2, -1) m, T = 1 s,
    q0 by the start rule (IK from ``qpos0``); with limited joints (``--joint-limits human``) q0 is
    :func:`inside_start`'s pose, on the same x0 but :data:`START_INSIDE` of each range inside it. Any other model: q0 its first keyframe (``qpos0`` without
    one), x0 the site there, xk = x0 + :data:`DEFAULT_REACH_M` :data:`DEFAULT_REACH_DIRECTION` (or the next
    direction :func:`default_end` tries, where that xk is out of reach), b = 0,
    T = 1 s; a given x0 is solved for by IK from that q0.

    Raises:
        UsageError: If a given point is not 3 finite numbers.
        UnreachableTargetError: If a given x0 is out of reach of the IK, or the start pose is outside a joint range.
    """
    m = robot.model
    given = {"start_m": start_m, "end_m": end_m, "bump_m": bump_m}
    for name, value in given.items():  # before any IK: a bad point is a usage error naming it
        if value is not None and _vec3(name, value).shape != (3,):
            raise UsageError(f"{name} must be 3 finite numbers, got {value!r}")
    if paper:
        out = {"start_m": PAPER_START_M, "end_m": PAPER_END_M, "bump_m": PAPER_BUMP_M, "q0_rad": None}
        if robot.limits.any:  # eq 90's q = 0 lies on a limit of the human ranges
            out["q0_rad"] = inside_start(robot, np.asarray(PAPER_START_M if start_m is None else start_m, dtype=float))
    else:
        seed = m.key_qpos[0].copy() if m.nkey else m.qpos0.copy()
        data = mujoco.MjData(m)
        data.qpos[:] = seed
        mujoco.mj_kinematics(m, data)
        tip = data.site_xpos[robot.site_id].copy()
        out = {"start_m": tuple(tip), "end_m": None if end_m is not None else tuple(default_end(robot, seed)),
               "bump_m": (0.0, 0.0, 0.0), "q0_rad": seed}
        if start_m is not None:
            out["q0_rad"] = solve_ik(robot, data, np.asarray(start_m, dtype=float), seed_rad=seed)
        require_inside(robot, out["q0_rad"], "the model's first keyframe" if start_m is None else
                       f"the start point {np.round(np.asarray(start_m, dtype=float), 6).tolist()} m")
    out.update({k: tuple(float(x) for x in np.asarray(v, dtype=float).reshape(3)) for k, v in given.items()
                if v is not None})
    out["duration_s"] = 1.0 if duration_s is None else float(duration_s)
    return out
