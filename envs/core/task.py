"""What a run asks of the arm: the tip reference over time, how long, and where it starts.

A task serves B simulations at once. :class:`ReachTask` is the reach of eqs 90-91, one
reach per simulation; :class:`PathTask` is any reference given as a function of time
(the null-space plot's back-and-forth motion). The start rule, shared by every path
(``arm4dof run``, campaigns, the environments)::

    q0  = inverse kinematics of x_ref(0) from qpos0 (or given)  + sigma_q  N(0, 1)
    qd0 = the policy's start velocity for xd_ref(0) at q0          + sigma_qd N(0, 1)

The start velocity is the criterion's own (eq 50 with its W, eq 19 for the extended
Jacobian), so that a reference that does not start at rest (eq 90 has xd(0) != 0) is
followed from the first step. Noise is drawn from each simulation's own generator, q
first, then qd, and only where its sigma is not 0.

Which reach a model gets unless told: :func:`~.model_reach.model_reach`. The rule's parts (its words, the
inverse kinematics, the noise) are in :mod:`.start`, and are importable from here too.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from arm4dof.controllers.base import Reference
from arm4dof.controllers.errors import check_finite, check_positive_int
from arm4dof.controllers.robot import Robot
from arm4dof.errors import UsageError

from .start import (REST_BLEND, START_RULE, START_RULE_REST, START_RULES, StartNoise, UnreachableTargetError,
                    solve_ik, start_angles, start_rule_text)
from .trajectory import PAPER_BUMP_M, HumanLikeReach

__all__ = ["START_RULE", "START_RULE_REST", "START_RULES", "start_rule_text", "REST_BLEND", "StartNoise", "ReachTask", "PathTask",
           "run_length_problem", "whole_steps", "solve_ik", "start_angles", "UnreachableTargetError"]

#: Largest number of (step, distinct reach) pairs tabulated ahead of a run (about 14 MB).
_TABLE_LIMIT = 200_000
#: Most steps one run may last (about 28 simulated hours at 1 ms).
MAX_STEPS = 100_000_000


def run_length_problem(name: str, run_s: ArrayLike, timestep_s: float) -> str | None:
    """Why runs of ``run_s`` [s] (a number or an array) cannot be simulated at the timestep h = ``timestep_s``
    [s], as a sentence naming ``name`` (and the index of the first bad entry of an array), or None: a run is
    finite and lasts at least one step h and at most :data:`MAX_STEPS` of them. The one rule of the tasks,
    the campaign specs and the environments' episodes; the caller raises its own error with it."""
    run, h = np.atleast_1d(np.asarray(run_s, dtype=float)), timestep_s
    for bad in (~np.isfinite(run), run < h, run > MAX_STEPS * h):  # NaN fails only the first test
        if bad.any():
            i = int(np.argmax(bad))
            value, where = float(run[i]), "" if np.ndim(run_s) == 0 else f"[{i}]"
            break
    else:
        return None
    if not np.isfinite(value):
        return f"{name}{where} must be finite, got {value!r} s"
    if value < h:
        return f"{name}{where} must be at least one physics step ({h} s), got {value!r} s"
    return (f"{name}{where} = {value!r} s is {value / h:.3g} physics steps of {h} s; a run lasts at most {MAX_STEPS} "
            f"({MAX_STEPS * h:g} s)")


def whole_steps(run_s: float, timestep_s: float) -> bool:
    """Whether a run of ``run_s`` [s] is a whole number of steps h = ``timestep_s`` [s], up to the rounding of
    the decimal numbers typed (1e-9 of a step per step): a run of another length ends at round(T / h) h, not at
    T. The tolerance stays far below half a step up to :data:`MAX_STEPS`."""
    steps = run_s / timestep_s
    return abs(steps - round(steps)) <= 1e-9 * max(1.0, steps)


class _Task:
    """Shared part of the tasks: step counts and the given start angles or velocities, per simulation."""

    def __init__(self, timestep_s: float, run_s: ArrayLike, batch_size: int, q0_rad: ArrayLike | None,
                 qd0_rad_s: ArrayLike | None = None) -> None:
        if isinstance(timestep_s, (bool, np.bool_)) or not isinstance(timestep_s, (int, float, np.number)) \
                or not np.isfinite(timestep_s) or timestep_s <= 0:
            raise UsageError(f"timestep_s must be a finite number > 0 [s] (the model's timestep), got {timestep_s!r}")
        self.timestep_s, self.batch_size = float(timestep_s), check_positive_int("batch_size", batch_size, error=UsageError)
        self.n_steps = np.zeros(self.batch_size, dtype=np.int64)
        self._given: dict[str, NDArray | None] = {"q": None, "qd": None}
        self._mask = {"q": np.zeros(self.batch_size, dtype=bool), "qd": np.zeros(self.batch_size, dtype=bool)}
        self._set_common(np.arange(self.batch_size), run_s, q0_rad, qd0_rad_s)

    def _set_common(self, ids: NDArray, run_s: ArrayLike, q0_rad: ArrayLike | None,
                    qd0_rad_s: ArrayLike | None) -> None:
        name = "the run length (duration_s or horizon_s)"
        run, h = _per_simulation(name, run_s, len(ids)), self.timestep_s
        problem = run_length_problem(name, run_s if np.ndim(run_s) == 0 else run, h)  # an index only for arrays
        if problem is not None:
            raise UsageError(problem)
        given = {}
        for key, name, value in (("q", "q0_rad", q0_rad), ("qd", "qd0_rad_s", qd0_rad_s)):
            if value is not None:  # checked before anything changes: a refused member keeps its old task
                given[key] = _per_member(name, value, len(ids))
                if not np.isfinite(given[key]).all():  # else the run would start diverged, flagged, not refused
                    raise UsageError(f"{name} must be finite, got {np.asarray(value).tolist()}")
        self.n_steps[ids] = np.round(run / h).astype(np.int64)
        for key in ("q", "qd"):
            self._mask[key][ids] = key in given
            if key in given:
                if self._given[key] is None:
                    self._given[key] = np.zeros((self.batch_size, given[key].shape[-1]))
                self._given[key][ids] = given[key]

    def check_robot(self, robot: Robot) -> None:
        """Raise :class:`UsageError` unless the given start angles have ``nq`` entries and velocities ``nv``."""
        for key, name, size in (("q", "q0_rad", robot.model.nq), ("qd", "qd0_rad_s", robot.model.nv)):
            given = self._given[key]
            if given is not None and given.shape[-1] != size:
                raise UsageError(f"{name} must have {size} entries per simulation for this model ((n,) or "
                                 f"(B, n) with n = {size}), got {given.shape[-1]}")

    def start_points_m(self, ids: NDArray) -> NDArray:
        """x_ref(0) of simulations ``ids``, ``(len(ids), 3)``."""
        raise NotImplementedError

    def start_q(self, robot: Robot, ids: NDArray) -> NDArray:
        """q0 without noise for simulations ``ids``: given, or IK of each distinct start point."""
        out = np.empty((len(ids), robot.model.nq))
        for row, (i, start) in enumerate(zip(ids, self.start_points_m(ids))):
            out[row] = self._given["q"][i] if self._mask["q"][i] else start_angles(robot, start)
        return out

    def start_qd(self, ids: NDArray, rule: NDArray) -> NDArray:
        """qd0 without noise for simulations ``ids``: given where it was, else ``rule`` (the policy's)."""
        mask = self._mask["qd"][ids]
        return np.where(mask[:, None], self._given["qd"][ids], rule) if mask.any() else rule


def _per_member(name: str, value: ArrayLike, batch: int, size: int | None = None) -> NDArray:
    """``value`` as a float ``(batch, size)`` array from ``(size,)``, ``(1, size)`` or ``(batch, size)`` (``size``
    None: any one length), or :class:`UsageError` naming ``name``, its shape and the shapes wanted."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be an array of numbers, got {value!r}") from None
    n = "n" if size is None else size
    rows_fit = arr.ndim == 1 or (arr.ndim == 2 and arr.shape[0] in (1, batch))
    if not rows_fit or (size is not None and arr.shape[-1] != size):
        raise UsageError(f"{name} must have shape ({n},) or ({batch}, {n}), got {arr.shape}")
    return np.broadcast_to(arr, (batch, arr.shape[-1]))


def _per_simulation(name: str, value: ArrayLike, batch: int) -> NDArray:
    """``value`` as a float ``(batch,)`` array from a number or ``(batch,)``, or :class:`UsageError`."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a number or {batch} numbers, got {value!r}") from None
    if arr.shape not in ((), (1,), (batch,)):
        raise UsageError(f"{name} must be a number or have shape ({batch},), got {arr.shape}")
    return np.broadcast_to(arr, (batch,))


def _check_path(path: Callable) -> None:
    """Raise :class:`UsageError` unless ``path`` is callable and ``path(0.0)`` is three finite ``(3,)`` arrays."""
    if not callable(path):
        raise UsageError(f"path must be a function t [s] -> (x [m], xd [m/s], xdd [m/s^2]), got {path!r}")
    try:
        values = tuple(path(0.0))
    except TypeError as exc:
        raise UsageError(f"path(0) must return (x, xd, xdd): {exc}") from exc
    if len(values) != 3:
        raise UsageError(f"path(0) must return (x, xd, xdd), each (3,), got {len(values)} values")
    for name, value in zip(("x_m", "xd_m_s", "xdd_m_s2"), values):
        arr = check_finite(f"path(0)'s {name}", value)
        if arr.shape != (3,):
            raise UsageError(f"path(0)'s {name} must be (3,), got {arr.shape}")


class PathTask(_Task):
    """A reference given as a function of time, the same for every simulation.

    Args:
        path: ``t [s] -> (x [m], xd [m/s], xdd [m/s^2])``, each ``(3,)``.
        timestep_s: The model's timestep [s]; duration_s: run length [s].
        batch_size: B; q0_rad: start angles (default: IK of ``path(0)``).

    Raises:
        UsageError: If ``path`` is not callable or ``path(0.0)`` (called here once) is not three finite
            ``(3,)`` arrays.
    """

    def __init__(self, path: Callable[[float], tuple[NDArray, NDArray, NDArray]], *, timestep_s: float,
                 duration_s: float, batch_size: int = 1, q0_rad: ArrayLike | None = None) -> None:
        super().__init__(timestep_s, duration_s, batch_size, q0_rad)
        _check_path(path)
        self.path = path

    def start_points_m(self, ids: NDArray) -> NDArray:
        return np.broadcast_to(np.asarray(self.path(0.0)[0], dtype=float), (len(ids), 3))

    def reference(self, time_s: NDArray, k: int | None = None) -> Reference:
        """The reference at each simulation's clock ``time_s`` ``(B,)``."""
        x, xd, xdd = (np.stack(v) for v in zip(*(self.path(float(t)) for t in time_s)))
        return Reference(x, xd, xdd)


class ReachTask(_Task):
    """The human-like reach of eqs 90-91, one reach per simulation.

    Args:
        start_m, end_m: x0 and xk [m], ``(3,)`` or ``(B, 3)``.
        duration_s: T [s], scalar or ``(B,)``.
        horizon_s: How long each run lasts [s] (default T): K = round(horizon / h) steps; a
            horizon past T holds x_k at rest, a shorter one truncates the reach.
        timestep_s: The model's timestep h [s].
        batch_size: B.
        q0_rad: Start angles ``(n,)`` or ``(B, n)``, finite; default the IK of x0.
        qd0_rad_s: Start velocities ``(n,)`` or ``(B, n)``, finite; default the policy's start velocity.
        bump_m: The vector multiplying beta(t) in eq 90.
        rest_blend: s_b of a reach that starts at rest (:class:`~.trajectory.HumanLikeReach`); default 0, eq 90.
    """

    def __init__(self, *, timestep_s: float, batch_size: int = 1, start_m: ArrayLike = (1.0, 1.0, 1.0),
                 end_m: ArrayLike = (1.2, 0.6, 1.1), duration_s: ArrayLike = 1.0,
                 horizon_s: ArrayLike | None = None, q0_rad: ArrayLike | None = None,
                 qd0_rad_s: ArrayLike | None = None, bump_m: ArrayLike = PAPER_BUMP_M,
                 rest_blend: float = 0.0) -> None:
        super().__init__(timestep_s, duration_s if horizon_s is None else horizon_s, batch_size, q0_rad, qd0_rad_s)
        b = self.batch_size
        self.reach = HumanLikeReach(_per_member("start_m", start_m, b, 3).copy(),
                                    _per_member("end_m", end_m, b, 3).copy(),
                                    _per_simulation("duration_s", duration_s, b).copy(),
                                    bump_m, rest_blend)
        self._tabulate()

    def set_members(self, ids: NDArray, *, start_m: ArrayLike, end_m: ArrayLike, duration_s: ArrayLike,
                    horizon_s: ArrayLike | None = None, q0_rad: ArrayLike | None = None,
                    qd0_rad_s: ArrayLike | None = None) -> None:
        """Give simulations ``ids`` new reaches (the batched environment's resets); the table goes."""
        ids = np.asarray(ids, dtype=np.int64)
        self._set_common(ids, duration_s if horizon_s is None else horizon_s, q0_rad, qd0_rad_s)
        r = self.reach
        start, end, duration = r.start_m.copy(), r.end_m.copy(), r.duration_s.copy()
        start[ids], end[ids], duration[ids] = start_m, end_m, duration_s
        self.reach, self._table = HumanLikeReach(start, end, duration, r.bump_m, r.rest_blend), None

    def start_points_m(self, ids: NDArray) -> NDArray:
        return self.reach.start_m[ids]

    def unreachable(self, robot: Robot) -> NDArray:
        """Which simulations' end points x_k lie beyond the arm's reach (:meth:`Robot.out_of_reach`), ``(B,)``:
        known before the run, and the reach cannot end where it should."""
        return robot.out_of_reach(self.reach.end_m)

    def _tabulate(self) -> None:
        """The reference of every step k = 0..max K for each distinct reach, when it is small enough.

        ``times[k]`` repeats MuJoCo's own clock (``time += h`` per step), so while every clock of
        the batch reads ``times[k]`` row k is the reach at that time, the same arithmetic on the
        same numbers, hence the same bits.
        """
        r = self.reach
        self._times, self._table, self._broadcast = np.empty(0), None, False
        keys = np.concatenate([r.start_m, r.end_m, r.duration_s[:, None]], axis=1)
        uniq, index = np.unique(keys, axis=0, return_inverse=True)
        steps = int(self.n_steps.max()) + 1
        if len(uniq) * steps > _TABLE_LIMIT:
            return
        # 0, h, h + h, ...: added one by one, as MuJoCo advances its clock
        times = np.add.accumulate(np.concatenate([[0.0], np.full(steps - 1, self.timestep_s)]))
        self._times, self._index = times, index.reshape(-1)
        table = HumanLikeReach(uniq[:, 0:3], uniq[:, 3:6], uniq[:, 6], r.bump_m, r.rest_blend)(times[:, None])
        self._broadcast = len(uniq) == 1
        if self._broadcast:  # one reach for the batch: row k is a read-only (B, 3) view
            table = tuple(np.broadcast_to(v, (len(times), self.batch_size, 3)) for v in table)
        self._table = table

    def reference(self, time_s: NDArray, k: int | None = None) -> Reference:
        """The reference at each simulation's clock ``time_s`` ``(B,)``.

        ``k`` is the step count shared by every clock, or None when they may differ (after a
        reset); with it, the reference is a row of the table.
        """
        if k is None or self._table is None or k >= len(self._times):
            return Reference(*self.reach(time_s))
        x, xd, xdd = self._table
        if self._broadcast:
            return Reference(x[k], xd[k], xdd[k])
        index = self._index
        return Reference(x[k][index], xd[k][index], xdd[k][index])
