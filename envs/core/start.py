"""How a run starts: the start rule's words, inverse kinematics of the first reference point, the start noise.

The rule (shared by every path: ``arm4dof run``, campaigns, the environments; :mod:`.task` applies it)::

    q0  = inverse kinematics of x_ref(0) from qpos0 (or given)  + sigma_q  N(0, 1)
    qd0 = the policy's start velocity for xd_ref(0) at q0          + sigma_qd N(0, 1)
"""

from __future__ import annotations

import operator
import threading
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from arm4dof.controllers.pseudoinverse import WeightedPinv
from arm4dof.controllers.robot import Robot
from arm4dof.errors import UsageError

__all__ = ["START_RULE", "START_RULE_REST", "START_RULES", "REST_BLEND", "IK_RANGE_SEEDS", "IK_RETRY_SEEDS",
           "StartNoise", "UnreachableTargetError", "beyond_reach_text", "newton_ik", "outside_ranges", "solve_ik",
           "start_angles", "start_rule_text"]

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
    """Joint angles whose tip is at ``target_m`` [m] to ``tol_m`` (accepted at 1e-9 m): first 100 Newton steps
    of the minimum-norm pseudoinverse from ``seed_rad`` (default the model's ``qpos0``); if they fail, and the
    point lies inside the reach band (:meth:`Robot.out_of_reach`), damped least squares (:func:`_damped_ik`)
    from that seed and then from each of :data:`IK_RETRY_SEEDS` fixed configurations in the joint ranges.
    Newton's angles that reach the point outside a joint range are replaced by the retries' (inside the ranges,
    from the seed and the first :data:`IK_RANGE_SEEDS` fixed ones) when one of them reaches it, and kept
    otherwise, for the caller's range check to name the joint. The result depends only on the robot, the target
    and the seed.

    Raises:
        UnreachableTargetError: Naming the point [m]: beyond the reach band (its distance from the base and the
            band's bounds), or inside it but reached by no attempt (the best residual [m] and the seeds tried).
    """
    seed = (robot.model.qpos0 if seed_rad is None else np.asarray(seed_rad, dtype=float)).copy()
    q, residual_m = newton_ik(robot, data, target_m, seed, tol_m)
    target = np.asarray(target_m, dtype=float)
    if not residual_m <= 1e-9:  # also a NaN residual (a NaN or infinite target), which _retry_ik refuses
        return _retry_ik(robot, data, target, tol_m, seed, residual_m)
    if not outside_ranges(robot, q).any():
        return q
    try:  # reached outside a joint range: angles inside the ranges, if one of the first seeds finds them
        return _retry_ik(robot, data, target, tol_m, seed, np.inf, IK_RANGE_SEEDS)
    except UnreachableTargetError:
        return q


def newton_ik(robot: Robot, data: mujoco.MjData, target_m: NDArray, seed_rad: NDArray, tol_m: float = 1e-12
              ) -> tuple[NDArray, float]:
    """:func:`solve_ik`'s first attempt: up to 100 Newton steps of the minimum-norm pseudoinverse from ``seed_rad``,
    stopped once the tip error is at most ``tol_m`` [m]; the angles and their residual [m] (NaN for a NaN target)."""
    m = robot.model
    q, jac, err = np.array(seed_rad, dtype=float), np.zeros((3, m.nv)), np.full(3, np.inf)
    for _ in range(100):
        err = _tip_error(robot, data, target_m, q)
        if np.linalg.norm(err) <= tol_m:
            break
        mujoco.mj_jacSite(m, data, jac, None, robot.site_id)
        q = q + WeightedPinv().solve(jac[None], np.eye(m.nv), err[None]).x[0]
    return q, float(np.linalg.norm(err))


def outside_ranges(robot: Robot, q_rad: NDArray) -> NDArray:
    """Which dofs of ``q_rad`` [rad] lie outside their joint ranges (limited dofs only), ``(nv,)`` bool."""
    lim = robot.limits
    return lim.limited & ((q_rad < lim.low_rad) | (q_rad > lim.high_rad))


#: How many fixed configurations :func:`solve_ik` retries from after the given seed.
IK_RETRY_SEEDS = 32

#: How many of them it tries for angles inside the joint ranges when Newton's reach the point outside one (the
#: first ones of the same set): a point reached only outside the ranges pays for these alone.
IK_RANGE_SEEDS = 8


def _retry_ik(robot: Robot, data: mujoco.MjData, target_m: NDArray, tol_m: float, seed_rad: NDArray,
              best_m: float, count: int = IK_RETRY_SEEDS) -> NDArray:
    """:func:`_damped_ik` from ``seed_rad``, then from each of the first ``count`` fixed seeds (uniform in the
    joint ranges, an unlimited joint over [-pi, pi] rad; the same for every call), the first to reach
    ``target_m``."""
    if not np.isfinite(target_m).all():
        raise UnreachableTargetError(f"start point {target_m.tolist()} m is not 3 finite numbers")
    beyond = beyond_reach_text(robot, target_m)
    if beyond is not None:
        raise UnreachableTargetError(f"start point {_metres(target_m)} m is out of reach: {beyond}")
    lo, hi = robot.limits.low_rad, robot.limits.high_rad  # -inf/+inf where a dof is not limited
    free = np.isinf(lo)
    box_lo, box_hi = np.where(free, -np.pi, lo), np.where(free, np.pi, hi)
    seeds = np.random.default_rng(0).uniform(box_lo, box_hi, (IK_RETRY_SEEDS, robot.model.nv))
    for seed in (np.clip(seed_rad, lo, hi), *seeds[:count]):
        q, residual_m = _damped_ik(robot, data, target_m, seed, lo, hi, tol_m)
        if residual_m <= 1e-9:
            return q
        best_m = min(best_m, residual_m) if np.isfinite(best_m) else residual_m
    near, far = robot.reach_range_m
    raise UnreachableTargetError(
        f"start point {_metres(target_m)} m: inverse kinematics found no joint angles that reach it from "
        f"{count + 1} seeds (the given one or qpos0, and {count} fixed ones); the tip came "
        f"within {best_m:.3g} m of it. It is {_distance_m(robot, target_m):.4g} m from the base "
        f"{_metres(robot.base_m)} m, inside the {near:.4g}-{far:.4g} m band of site {robot.site_name!r}, "
        f"but that band bounds the reach and is not the workspace: the point may lie outside it")


def _damped_ik(robot: Robot, data: mujoco.MjData, target_m: NDArray, q: NDArray, lo: NDArray, hi: NDArray,
               tol_m: float, steps: int = 300) -> tuple[NDArray, float]:
    """Damped least squares (Levenberg-Marquardt) on the tip error e, kept in the joint ranges [lo, hi]:

        dq = J^T (J J^T + (|e|^2 / 2 + mu) I)^-1 e

    with the error-dependent damping |e|^2 / 2 [m^2], which vanishes at the solution (so the last steps are
    Newton's), and mu [m^2], raised tenfold while a step does not lower |e| and lowered tenfold when one does.
    Returns the best q and its residual |e| [m] after ``steps`` steps, once |e| <= ``tol_m``, or once 25 steps
    lowered |e|^2 by less than 1 %."""
    m, jac, mu = robot.model, np.zeros((3, robot.model.nv)), 0.0
    mu_floor = 1e-9 * _distance_m(robot, target_m) ** 2 + 1e-12  # [m^2], the first damping of a refused step
    err = _tip_error(robot, data, target_m, q)
    for k in range(steps):
        cost = float(err @ err)
        if cost <= tol_m * tol_m:
            break
        if k % 25 == 0:  # a stall: a local minimum of |e| away from the target
            if k and cost > 0.99 * before:
                break
            before = cost
        mujoco.mj_jacSite(m, data, jac, None, robot.site_id)  # data is at q (_tip_error)
        step = jac.T @ np.linalg.solve(jac @ jac.T + (0.5 * cost + mu) * np.eye(3), err)
        trial = np.clip(q + step, lo, hi)
        trial_err = _tip_error(robot, data, target_m, trial)
        if trial_err @ trial_err < cost:
            q, err, mu = trial, trial_err, 0.1 * mu
        else:
            mu = max(10.0 * mu, mu_floor)
            _tip_error(robot, data, target_m, q)
    return q, float(np.linalg.norm(err))


def _tip_error(robot: Robot, data: mujoco.MjData, target_m: NDArray, q: NDArray) -> NDArray:
    """``target_m - p(q)`` [m], leaving ``data`` at ``q``."""
    data.qpos[:] = q
    mujoco.mj_fwdPosition(robot.model, data)
    return target_m - data.site_xpos[robot.site_id]


def beyond_reach_text(robot: Robot, point_m: ArrayLike) -> str | None:
    """Why ``point_m`` [m] lies beyond the reach band (:meth:`Robot.out_of_reach`): its distance from the base and
    the band's bounds; None inside the band."""
    point = np.asarray(point_m, dtype=float).reshape(3)
    with np.errstate(over="ignore", invalid="ignore"):  # a point of 1e308 m is out of reach, not an overflow
        far_off = bool(robot.out_of_reach(point))
    if not far_off:
        return None
    near, far = robot.reach_range_m
    return (f"it is {_distance_m(robot, point):.4g} m from the base {_metres(robot.base_m)} m, and site "
            f"{robot.site_name!r} stays {near:.4g}-{far:.4g} m from it")


def _distance_m(robot: Robot, point_m: NDArray) -> float:
    """|point - base| [m], without squaring 1e300 to inf."""
    offset = np.asarray(point_m, dtype=float) - robot.base_m
    with np.errstate(over="ignore", invalid="ignore"):
        scale = float(np.abs(offset).max())
        return scale * float(np.linalg.norm(offset / scale)) if 0.0 < scale < np.inf else scale


def _metres(point_m: NDArray) -> list[float]:
    return np.round(np.asarray(point_m, dtype=float), 6).tolist()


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


class SeededGenerators:
    """One ``numpy.random.Generator`` per simulation, each made from its seed by ``numpy.random.default_rng``
    when it is first read, or set by assignment. The stream of a generator is its seed's whenever it is made,
    and a rollout whose start noise is zero never reads one, so it never makes one. A seed that is neither
    None nor an integer >= 0 (which ``default_rng`` always takes) has its generator made here, so that one
    ``default_rng`` refuses raises its error at construction, as a list of generators made at once would."""

    def __init__(self, seeds: Sequence[int | None]) -> None:
        self._seeds, self._made = list(seeds), {}
        for k, seed in enumerate(self._seeds):
            if seed is not None and not _plain_seed(seed):
                self._made[k] = np.random.default_rng(seed)

    def __len__(self) -> int:
        return len(self._seeds)

    def _index(self, i) -> int:
        k = operator.index(i)
        if not -len(self._seeds) <= k < len(self._seeds):
            raise IndexError(f"simulation {k} of {len(self._seeds)}")
        return k % len(self._seeds)

    def __getitem__(self, i) -> np.random.Generator:
        k = self._index(i)
        found = self._made.get(k)
        if found is None:
            found = self._made[k] = np.random.default_rng(self._seeds[k])
        return found

    def __setitem__(self, i, generator: np.random.Generator) -> None:
        self._made[self._index(i)] = generator


def _plain_seed(seed) -> bool:
    """Whether ``seed`` is an integer >= 0 (a Python or numpy one), a seed ``numpy.random.default_rng`` takes."""
    try:
        return operator.index(seed) >= 0
    except TypeError:
        return False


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

    def draw(self, which: str, rngs: Sequence[np.random.Generator], ids: NDArray, n: int) -> NDArray:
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
