"""The reaching task shared by the single and the batched environment.

Everything that decides *what* an episode is lives here, so ``Arm4DOFEnv`` and
``BatchedArm4DOFEnv`` run the same code and give bit-identical episodes:
the observation layout and bounds, the reset options, the initial state
(inverse kinematics and a consistent start velocity) and the reward.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import mujoco
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from arm4dof.controllers.base import Reference
from arm4dof.controllers.pseudoinverse import WeightedPinv
from arm4dof.controllers.robot import Robot

from arm4dof.envs.core.trajectory import PAPER_BUMP_M, HumanLikeReach

__all__ = ["RESET_OPTIONS", "DIVERGENCE_WARNINGS", "Episode", "RewardWeights", "observation_space",
           "observation_slices", "plan_episode", "solve_ik", "check_weight"]

#: Keys ``reset(options=...)`` accepts.
RESET_OPTIONS = frozenset({"start_m", "end_m", "duration_s", "settle_s", "q0_rad", "qd0_rad_s", "noise"})
#: MuJoCo warnings that mean the simulation diverged (MuJoCo then resets the data itself).
DIVERGENCE_WARNINGS = frozenset(int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                                                  mujoco.mjtWarning.mjWARN_BADQACC))
WARNING_NAMES = tuple(mujoco.mjtWarning(i).name for i in range(int(mujoco.mjtWarning.mjNWARNING)))
_BOUND = 1e9  # finite sentinel for unbounded quantities (angles, rates, currents, reference)


def check_weight(name: str, value: float) -> float:
    """Return a finite, non-negative float or raise ``ValueError`` naming it."""
    value = float(value)
    if not np.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {value}")
    return value


def observation_slices(nv: int, nu: int) -> dict[str, slice]:
    """Name -> slice of the flat observation: q, qd, current, tip, x_ref, xd_ref, xdd_ref."""
    sizes = (("q_rad", nv), ("qd_rad_s", nv), ("current_a", nu), ("tip_m", 3),
             ("x_ref_m", 3), ("xd_ref_m_s", 3), ("xdd_ref_m_s2", 3))
    out, start = {}, 0
    for name, size in sizes:
        out[name] = slice(start, start + size)
        start += size
    return out


def observation_space(nv: int, nu: int) -> spaces.Box:
    """Finite float64 bounds: +-1e9 for q, qd, currents and the reference, +-1e3 m for the tip."""
    sl = observation_slices(nv, nu)
    high = np.full(sl["xdd_ref_m_s2"].stop, _BOUND)
    high[sl["tip_m"]] = 1e3
    return spaces.Box(-high, high, dtype=np.float64)


@dataclass(frozen=True)
class RewardWeights:
    """Weights of r = -w_x |x_ref - x| - w_E E_el - w_u sum (u / u_max)^2.

    Attributes:
        tracking_per_m: w_x, per metre of tip error [1/m].
        energy_per_j: w_E, per joule of electrical energy drawn in the step (eq 9's sum u i dt) [1/J].
        effort: w_u, on the squared normalised voltages [-].
    """

    tracking_per_m: float = 1.0
    energy_per_j: float = 0.0
    effort: float = 0.0

    def __post_init__(self) -> None:
        for name in ("tracking_per_m", "energy_per_j", "effort"):
            check_weight(name, getattr(self, name))

    def terms(self, error_m: NDArray, energy_j: NDArray, u_norm: NDArray) -> tuple[NDArray, ...]:
        """Reward terms ``(tracking, energy, effort)``, batched over leading axes."""
        return (-self.tracking_per_m * error_m, -self.energy_per_j * energy_j,
                -self.effort * np.sum(u_norm * u_norm, axis=-1))


@dataclass(frozen=True)
class Episode:
    """One episode's reference and initial state."""

    reach: HumanLikeReach
    n_steps: int
    q0_rad: NDArray
    qd0_rad_s: NDArray


def _vector(name: str, value: ArrayLike, size: int) -> NDArray:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {size} finite numbers, got {value!r}")
    return arr


def solve_ik(robot: Robot, data: mujoco.MjData, target_m: NDArray, *, tol_m: float = 1e-12) -> NDArray:
    """Joint angles whose tip is at ``target_m``, by damped Newton from the model's ``qpos0``.

    Raises:
        ValueError: If the target is not reached to 1e-9 m (out of the workspace).
    """
    m = robot.model
    q = m.qpos0.copy()
    jac = np.zeros((3, m.nv))
    for _ in range(100):
        data.qpos[:] = q
        mujoco.mj_fwdPosition(m, data)
        err = target_m - data.site_xpos[robot.site_id]
        if np.linalg.norm(err) <= tol_m:
            return q
        mujoco.mj_jacSite(m, data, jac, None, robot.site_id)
        q = q + WeightedPinv().solve(jac[None], np.eye(m.nv), err[None]).x[0]
    if np.linalg.norm(err) > 1e-9:
        raise ValueError(f"start point {target_m} is out of reach (residual {np.linalg.norm(err):.3g} m)")
    return q


def _consistent_velocity(robot: Robot, data: mujoco.MjData, q: NDArray, reach: HumanLikeReach) -> NDArray:
    """Minimum-norm qd with J qd = xd_ref(-h/2) (eq 50 at t = 0), so the tip starts on the reference."""
    m = robot.model
    data.qpos[:] = q
    mujoco.mj_fwdPosition(m, data)
    jac = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, data, jac, None, robot.site_id)
    xd_lag = Reference(*reach(0.0)).lagged_velocity(m.opt.timestep)
    return WeightedPinv().solve(jac[None], np.eye(m.nv), xd_lag[None]).x[0]


def plan_episode(robot: Robot, scratch: mujoco.MjData, defaults: Mapping[str, Any],
                 options: Mapping[str, Any] | None, rng: np.random.Generator, dt_s: float) -> Episode:
    """Validate the reset options and draw the initial state.

    The noise is ``U(-noise, noise)`` on every q (always drawn) and then on every qd,
    in that order, so a seed fixes the episode.

    Args:
        robot: The arm.
        scratch: An ``MjData`` this function may overwrite.
        defaults: ``start_m``, ``end_m``, ``duration_s``, ``settle_s`` and ``noise``.
        options: ``reset`` options, keys in :data:`RESET_OPTIONS`.
        rng: The environment's generator.
        dt_s: Control period [s].
    """
    opts = dict(options or {})
    unknown = set(opts) - RESET_OPTIONS
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}; valid: {sorted(RESET_OPTIONS)}")
    cfg = {**defaults, **opts}
    nv = robot.nv
    start, end = _vector("start_m", cfg["start_m"], 3), _vector("end_m", cfg["end_m"], 3)
    duration, settle = float(cfg["duration_s"]), check_weight("settle_s", cfg["settle_s"])
    reach = HumanLikeReach(start, end, duration, PAPER_BUMP_M)
    noise = check_weight("noise", cfg["noise"])
    q0 = _vector("q0_rad", cfg["q0_rad"], nv) if cfg.get("q0_rad") is not None else solve_ik(robot, scratch, start)
    q0 = q0 + rng.uniform(-noise, noise, nv)
    if cfg.get("qd0_rad_s") is not None:
        qd0 = _vector("qd0_rad_s", cfg["qd0_rad_s"], nv)
    else:
        qd0 = _consistent_velocity(robot, scratch, q0, reach)
    qd0 = qd0 + rng.uniform(-noise, noise, nv)
    n_steps = max(1, int(round((duration + settle) / dt_s)))
    return Episode(reach=reach, n_steps=n_steps, q0_rad=q0, qd0_rad_s=qd0)
