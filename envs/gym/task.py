"""The reaching task as both Gymnasium environments see it: episodes, observation, reward and info.

Everything that decides what an episode is and what the agent is told lives here, written
once over a leading batch axis, so that ``Arm4DOFEnv`` (B = 1) and ``BatchedArm4DOFEnv``
run the same code and give bit-identical episodes. The simulation itself is the core's
rollout; the start state follows its start rule (:mod:`arm4dof.envs.core.start`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import mujoco
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from arm4dof.controllers.base import Reference
from arm4dof.controllers.errors import check_gain
from arm4dof.controllers.layout import StateLayout
from arm4dof.controllers.state import State
from arm4dof.envs.core.task import MAX_STEPS
from arm4dof.errors import UsageError

from arm4dof.controllers.compiled import kernels

_task = kernels("envs.gym._task")  # envs/gym/_task.pyx, compiled at install

__all__ = ["RESET_OPTIONS", "WARNING_NAMES", "Episode", "RewardWeights", "check_weight", "observation_space",
           "observation_slices", "plan_episode", "reset_options", "Scoring", "INFO_KEYS", "OBSERVED_STATE"]

#: Keys ``reset(options=...)`` accepts.
RESET_OPTIONS = frozenset({"start_m", "end_m", "duration_s", "settle_s", "q0_rad", "qd0_rad_s", "noise"})
#: Names of MuJoCo's warnings, by index.
WARNING_NAMES = tuple(mujoco.mjtWarning(i).name for i in range(int(mujoco.mjtWarning.mjNWARNING)))
_BOUND = 1e9  # finite sentinel for unbounded quantities (angles, rates, currents, reference)


def check_weight(name: str, value: float) -> float:
    """Return a finite, non-negative float or raise :class:`UsageError` naming it (a string or a bool is not
    one): :func:`~arm4dof.controllers.errors.check_gain`, the controllers' own test of a gain."""
    return check_gain(name, value, error=UsageError)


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


#: Columns of :class:`Scoring`'s info table, in order.
INFO_KEYS = ("tracking_error_m", "reward_tracking", "reward_energy", "reward_effort", "electrical_power_w",
             "energy_j")
_REWARD = len(INFO_KEYS)  # the score table's column past the info keys
#: Observation entries read from the state: (observation name, State field).
OBSERVED_STATE = (("q_rad", "q"), ("qd_rad_s", "qd"), ("current_a", "current_a"), ("tip_m", "tip_m"))


class Scoring:
    """The observation, reward and info table of one control period, for B simulations at once.

        tracking = -w_x |x_ref - x|,   energy = -w_E E,   effort = -w_u sum (u / u_max)^2

    from the state and reference after the period, the energy E drawn in it [J] and the held
    voltages u [V]; one compiled pass reads the state's buffer.

    Args:
        layout: The robot's state layout. slices: :func:`observation_slices`.
        weights: The reward weights. u_max_v: Voltage limit per motor [V]. dt_s: The control period [s].
    """

    def __init__(self, layout: StateLayout, slices: dict[str, slice], weights: RewardWeights, u_max_v: NDArray,
                 dt_s: float) -> None:
        self.layout, self.slices, self.weights = layout, slices, weights
        self.u_max_v, self.dt_s = np.asarray(u_max_v, dtype=float), float(dt_s)
        self._plans: dict[int, NDArray] = {}
        self._starts = tuple(slices[name].start for name in ("tip_m", "x_ref_m", "xd_ref_m_s", "xdd_ref_m_s2")) + (
            slices["xdd_ref_m_s2"].stop,)
        self._constants = (self.u_max_v, self.dt_s, weights.tracking_per_m, weights.energy_per_j, weights.effort)

    def _plan(self, batch_size: int) -> NDArray:
        """Rows (buffer offset, per-simulation size, observation start) of the observed state fields."""
        plan = self._plans.get(batch_size)
        if plan is None:
            at = self.layout.offsets(batch_size)
            plan = self._plans[batch_size] = np.array(
                [(getattr(at, field), self.slices[name].stop - self.slices[name].start, self.slices[name].start)
                 for name, field in OBSERVED_STATE], dtype=np.int64)
        return plan

    def __call__(self, state: State, ref: Reference, energy_j: NDArray, voltage_v: NDArray
                 ) -> tuple[NDArray, NDArray, NDArray]:
        """``(observation (B, D), reward (B,), info table (B, len(INFO_KEYS)))`` (the reward is a view of
        the table's last column, past the info keys)."""
        # C-ordered copies where needed: a batch's ctrl array is strided, a shared reach's rows broadcast
        x, xd, xdd, energy, u = (np.ascontiguousarray(a, dtype=np.float64)
                                 for a in (ref.x_m, ref.xd_m_s, ref.xdd_m_s2, energy_j, voltage_v))
        obs, table = _task.score(state.buffer, self._plan(state.batch_size), x, xd, xdd, *self._starts, energy, u,
                                 *self._constants)
        return obs, table[:, _REWARD], table


@dataclass(frozen=True)
class Episode:
    """One episode's reach, length and start (noise not yet drawn).

    Attributes:
        start_m, end_m: x0, xk [m]. duration_s: T [s]. n_steps: control periods of T + settle.
        q0_rad, qd0_rad_s: given start, or None for the start rule's. noise: sigma of the start noise.
    """

    start_m: NDArray
    end_m: NDArray
    duration_s: float
    n_steps: int
    q0_rad: NDArray | None
    qd0_rad_s: NDArray | None
    noise: float

    def task_key(self) -> tuple:
        """What decides the episode's core task (all but the noise), as a hashable tuple."""
        return (_key(self.start_m), _key(self.end_m), self.duration_s, self.n_steps, _key(self.q0_rad),
                _key(self.qd0_rad_s))


def _key(value: NDArray | None) -> tuple | None:
    return None if value is None else tuple(np.asarray(value, dtype=float).ravel().tolist())


def _vector(name: str, value: ArrayLike, size: int) -> NDArray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be {size} finite numbers, got {value!r}") from None
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        raise UsageError(f"{name} must be {size} finite numbers, got {value!r}")
    return arr


def reset_options(options: Any) -> dict[str, Any]:
    """``reset(options=...)`` as a new dict: None is no options; anything but a mapping is a
    :class:`UsageError` naming what was given."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise UsageError(f"reset options must be a dict with keys in {sorted(RESET_OPTIONS)}, "
                         f"got {type(options).__name__} {options!r}")
    return dict(options)


def _episode_steps(duration_s: float, settle_s: float, dt_s: float, timestep_s: float) -> int:
    """Control periods of an episode, round((T + settle) / dt) >= 1, or :class:`UsageError` when T is
    shorter than one physics step or the episode longer than ``MAX_STEPS`` physics steps (the env's
    memory does not grow with the episode: the reference is tabulated up to a fixed size)."""
    if duration_s < timestep_s:
        raise UsageError(f"duration_s must be at least one physics step ({timestep_s} s), got {duration_s!r} s")
    total_s = duration_s + settle_s
    n_steps = max(1, int(round(total_s / dt_s)))
    frame_skip = int(round(dt_s / timestep_s))
    limit = f"an episode lasts at most {MAX_STEPS} physics steps ({MAX_STEPS * timestep_s:g} s)"
    if frame_skip > MAX_STEPS:  # one control step alone is too long, whatever the episode's duration
        raise UsageError(f"frame_skip = {frame_skip} makes one control step {dt_s:g} s ({frame_skip} physics "
                         f"steps of {timestep_s} s); {limit}: choose a smaller frame_skip")
    physics_steps = n_steps * frame_skip
    if physics_steps > MAX_STEPS:
        raise UsageError(f"duration_s + settle_s = {total_s:g} s is {n_steps} control steps of {dt_s:g} s "
                         f"(frame_skip = {frame_skip}), {physics_steps:.3g} physics steps of {timestep_s} s; {limit}")
    return n_steps


def plan_episode(nv: int, defaults: Mapping[str, Any], options: Any, dt_s: float, *,
                 timestep_s: float) -> Episode:
    """Validate the reset options over the defaults and describe the episode.

    Args:
        nv: Number of joints.
        defaults: ``start_m``, ``end_m``, ``duration_s``, ``settle_s``, ``q0_rad`` and ``noise``; the default
            ``q0_rad`` goes with the default ``start_m`` only (a reset that moves the start without a q0 gets IK).
        options: ``reset`` options, a mapping with keys in :data:`RESET_OPTIONS` (or None).
        dt_s: Control period [s].
        timestep_s: Physics timestep h [s]: T >= h, and the episode at most ``MAX_STEPS`` of them.

    Raises:
        UsageError: Naming the first bad option.
    """
    opts = reset_options(options)
    unknown = set(opts) - RESET_OPTIONS
    if unknown:
        raise UsageError(f"unknown reset options {sorted(unknown)}; valid: {sorted(RESET_OPTIONS)}")
    cfg = {**defaults, **opts}
    duration = check_gain("duration_s", cfg["duration_s"], positive=True, error=UsageError)
    settle = check_weight("settle_s", cfg["settle_s"])
    n_steps = _episode_steps(duration, settle, dt_s, timestep_s)
    start = _vector("start_m", cfg["start_m"], 3)
    if "q0_rad" not in opts and not np.array_equal(start, np.asarray(defaults["start_m"], dtype=float)):
        cfg["q0_rad"] = None  # the default q0 belongs to the default start: a moved start is solved by IK
    q0 = None if cfg.get("q0_rad") is None else _vector("q0_rad", cfg["q0_rad"], nv)
    qd0 = None if cfg.get("qd0_rad_s") is None else _vector("qd0_rad_s", cfg["qd0_rad_s"], nv)
    return Episode(start_m=start, end_m=_vector("end_m", cfg["end_m"], 3),
                   duration_s=duration, n_steps=n_steps, q0_rad=q0, qd0_rad_s=qd0,
                   noise=check_weight("noise", cfg["noise"]))
