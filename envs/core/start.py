"""How a run starts: the start rule's words, inverse kinematics of the first reference point, the start noise.

The rule (shared by every path: ``arm4dof run``, campaigns, the environments; :mod:`.task` applies it)::

    q0  = inverse kinematics of x_ref(0) from qpos0 (or given)  + sigma_q  N(0, 1)
    qd0 = the policy's start velocity for xd_ref(0) at q0          + sigma_qd N(0, 1)
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from arm4dof.controllers.pseudoinverse import WeightedPinv
from arm4dof.controllers.robot import Robot
from arm4dof.errors import UsageError

__all__ = ["START_RULE", "START_RULE_REST", "START_RULES", "REST_BLEND", "StartNoise", "UnreachableTargetError",
           "solve_ik", "start_angles", "start_rule_text"]

#: The start rule in words, as provenance records name it.
START_RULE = ("q0 = IK of x_ref(0) from qpos0 (or given) + sigma_q N(0,1); "
              "qd0 = the policy's start velocity for xd_ref(-h/2) at q0 + sigma_qd N(0,1)")

#: s_b of the reach that starts at rest (``ReachTask(rest_blend=...)``, ``HumanLikeReach``).
REST_BLEND = 0.2

#: The start rule of ``--start rest``: every criterion from the same state, on a reference at rest at t = 0.
START_RULE_REST = ("q0 = IK of x_ref(0) from qpos0 (or given) + sigma_q N(0,1); qd0 = 0 + sigma_qd N(0,1); "
                   "x_ref = eq 90 - g(t/T) b, g(s) = s (1 - s/s_b)^3 (1 + (3 - 2 s_b) s/s_b) on [0, s_b], "
                   f"s_b = {REST_BLEND} (C2, xd_ref(0) = 0; eq 90 from t = s_b T)")

#: Start rules by name: ``consistent`` (the default, :data:`START_RULE`) and ``rest`` (:data:`START_RULE_REST`).
START_RULES = {"consistent": START_RULE, "rest": START_RULE_REST}

class UnreachableTargetError(UsageError):
    """A start point that inverse kinematics cannot reach, or an end point outside the arm's reach."""


def solve_ik(robot: Robot, data: mujoco.MjData, target_m: NDArray, *, tol_m: float = 1e-12,
             seed_rad: NDArray | None = None) -> NDArray:
    """Joint angles whose tip is at ``target_m``, by Newton steps of the minimum-norm pseudoinverse
    from ``seed_rad`` (default the model's ``qpos0``).

    Raises:
        UnreachableTargetError: If the target is not reached to 1e-9 m.
    """
    m = robot.model
    q = (m.qpos0 if seed_rad is None else np.asarray(seed_rad, dtype=float)).copy()
    jac, err = np.zeros((3, m.nv)), np.full(3, np.inf)
    for _ in range(100):
        data.qpos[:] = q
        mujoco.mj_fwdPosition(m, data)
        err = target_m - data.site_xpos[robot.site_id]
        if np.linalg.norm(err) <= tol_m:
            return q
        mujoco.mj_jacSite(m, data, jac, None, robot.site_id)
        q = q + WeightedPinv().solve(jac[None], np.eye(m.nv), err[None]).x[0]
    if np.linalg.norm(err) > 1e-9:
        raise UnreachableTargetError(f"start point {np.round(target_m, 6).tolist()} m is out of reach "
                                     f"(inverse kinematics residual {np.linalg.norm(err):.3g} m)")
    return q


_IK_MEMO: "weakref.WeakKeyDictionary[Robot, tuple[mujoco.MjData, dict]]" = weakref.WeakKeyDictionary()
_IK_MEMO_SIZE = 4096
_IK_LOCK = threading.Lock()


def start_angles(robot: Robot, target_m: ArrayLike) -> NDArray:
    """:func:`solve_ik` of ``target_m``, remembered per robot (the same target gives the same angles,
    so an environment's resets solve it once); read-only ``(nq,)``."""
    key = tuple(float(v) for v in np.asarray(target_m, dtype=float).reshape(3))
    with _IK_LOCK:  # one scratch MjData per robot: rollouts on two threads may start at once
        scratch, memo = _IK_MEMO.get(robot) or _IK_MEMO.setdefault(robot, (mujoco.MjData(robot.model), {}))
        found = memo.get(key)
        if found is None:
            if len(memo) >= _IK_MEMO_SIZE:
                memo.clear()
            found = memo[key] = solve_ik(robot, scratch, np.array(key))
            found.flags.writeable = False
    return found


@dataclass(frozen=True)
class StartNoise:
    """Standard deviations of the start noise, scalars or one per simulation ``(B,)``.

    Attributes:
        q_rad: On every joint angle [rad].
        qd_rad_s: On every joint velocity [rad/s].
    """

    q_rad: ArrayLike = 0.0
    qd_rad_s: ArrayLike = 0.0

    def __post_init__(self) -> None:
        for name in ("q_rad", "qd_rad_s"):
            v = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(v)) or np.any(v < 0):
                raise UsageError(f"start noise {name} must be finite and >= 0, got {getattr(self, name)!r}")

    def draw(self, which: str, rngs: list[np.random.Generator], ids: NDArray, n: int) -> NDArray:
        """``sigma * N(0, 1)`` for simulations ``ids``, ``(len(ids), n)``; zero rows draw nothing."""
        sigma = np.broadcast_to(np.asarray(getattr(self, which), dtype=float), (len(rngs),))
        out = np.zeros((len(ids), n))
        for row, i in enumerate(ids):
            if sigma[i] > 0:
                out[row] = sigma[i] * rngs[i].standard_normal(n)
        return out


def start_rule_text(name: str, noise: StartNoise | None = None) -> str:
    """Start rule ``name`` (a key of :data:`START_RULES`) as a run records it: the rule with the values of its
    start noise's standard deviations written after it (sigma_q [rad], sigma_qd [rad/s]; 0 without noise)."""
    noise = noise or StartNoise()
    sigmas = [np.asarray(v, dtype=float) for v in (noise.q_rad, noise.qd_rad_s)]
    q, qd = (f"{float(v):g}" if v.ndim == 0 else str(v.tolist()) for v in sigmas)
    return f"{START_RULES[name]} (sigma_q = {q} rad, sigma_qd = {qd} rad/s)"
