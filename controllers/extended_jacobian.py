"""Extended-Jacobian alternative of section 3.1, eqs 13-20: synergy as l = n - m constraints.

    f(q) = 0                                                      (eq 13)
    J_EXT = [J; df/dq],  qd = J_EXT^-1 [xd*; -k_f f(q)]            (eqs 18-19)
    qdd_r = J_EXT^-1 ([xdd*; -k_f (df/dq) qd] - Jdot_EXT qd_r)      (d/dt of eq 18)

``-k_f f`` pulls the arm back onto the synergy manifold if it leaves it (eq 20
integrates without it). The torques follow from eq 53 with a joint velocity
loop, as for the velocity criterion. Criterion value: I = |f|^2 / 2 (eq 21).

J_EXT is square: the synergy fixes the self-motion, and there is no null space to add a cost in.
The equivalent place for the joint-limit barrier (:mod:`~arm4dof.controllers.limits`) is the rate
the synergy rows ask for: with Z = J_EXT^-1 [0; I] (the joint motions that keep the tip and move
f alone, J Z = 0) and c = g dP/dq (g = ``limit_gain`` [1/s], as for the velocity criterion),

    qd = J_EXT^-1 [xd*; -k_f (f(q) - s) - y],   y = (Z^T Z)^-1 Z^T c,   ds/dt = -y,   s(0) = f(q(0))

adds -Z y = -(I - J^PI J) g dP/dq, the push projected onto the task's null space (the velocity
criterion's term with W = I, whatever the synergy's scale): a self-motion downhill of P that leaves
the tip alone. The shift s moves the manifold k_f pulls towards along with the arm (f - s stays 0), so
that k_f does not undo the push: without it the arm would only lean y / k_f off the manifold. s starts
at f(q(0)), so that on a limited arm the synergy holds about the start pose (a start strictly inside the
ranges, e.g. the paper's arm with ``--joint-limits human``, need not lie on f = 0).

The whole step (J_EXT, its LU factor and determinant, the tip feedback, the barrier's Z, y and s, both
solves and I) is one compiled kernel, ``controllers/_extended_jacobian.pyx``, fed either way that
:meth:`ExtendedJacobianController._synergy` says; only the barrier's cost (limited models) and, for a
singular member under ``on_singular="damp"``, its lambda^2 (numpy's SVD) are computed in Python.
The constraints themselves (f(q), the linear and default synergies) are :mod:`.synergy_constraint`'s.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from arm4dof.errors import moved_names

from .base import Controller, Resolution
from .compiled import NO_ARRAY, kernels, optional_rows
from .errors import ControllerInputError, SingularJacobianError, check_finite, check_gain
from .reference import Reference
from .robot import Robot
from .state import State
from .synergy_constraint import Constraint, LinearSynergy, as_constraint, default_synergy

_kernel = kernels("controllers._extended_jacobian")  # controllers/_extended_jacobian.pyx, compiled at install
_NO_DAMPING = np.zeros(0)  # lambda^2 not known: the kernel stops at a singular member
_NONE_1D = np.zeros(0)  # no offset b

__all__ = ["ExtendedJacobianController", "ON_SINGULAR"]

#: Public names the split moved out of this module: importing one from here names its module now.
__getattr__ = moved_names(__name__, {"finger_coupling": "arm4dof.controllers.synergy_constraint",
                                     "held_joints": "arm4dof.controllers.synergy_constraint"})

#: Values of ``on_singular``: raise on a singular J_EXT, or damp it per batch member.
ON_SINGULAR = ("raise", "damp")


class ExtendedJacobianController(Controller):
    """Resolve redundancy by synergy constraints and the square extended Jacobian.

    Args:
        robot: The arm.
        constraint: ``q (B, n) -> (f (B, l), df/dq (B, l, n))`` with ``l = n - 3``, finite
            wherever the arm goes, or ``{"matrix": A, "offset": b}`` for the
            :class:`~.synergy_constraint.LinearSynergy` A q - b; default
            :func:`~.synergy_constraint.default_synergy`: up to 4 joints the
            finger-like coupling q_k = (2/3) q_{k-1} of each joint past the third (the distal/proximal
            interphalangeal ratio of a human finger; ratio 1 is singular at q = 0 for the paper's
            arm, where joints 3 and 4 then move the tip in opposite directions), about the home pose;
            on more joints the n - 3 joints the tip needs least held at the home pose.
        kx: Task-space position feedback gain [1/s].
        kf: Constraint feedback gain [1/s].
        kv: Joint velocity tracking gain [1/s].
        det_tol: |det J_EXT| below which J_EXT counts as singular (eq 19 has no solution); a determinant of
            exactly 0 counts as singular whatever ``det_tol`` (0 included).
        on_singular: What a singular J_EXT does: ``"raise"`` (default) raises
            :class:`SingularJacobianError`; ``"damp"`` flags the batch members where it is
            singular and solves those by damped least squares, as the other criteria do
            (``J^T (J J^T + lambda^2 I)^-1``, lambda^2 from the smallest singular value as in
            :mod:`~arm4dof.controllers.pseudoinverse`), reported in ``damping`` (> 0 exactly
            there). The other members are solved exactly as with ``"raise"``. lambda^2 comes from
            numpy's SVD of those members' J_EXT; the kernel then solves the step again with it.

    Raises:
        ControllerInputError: Naming a constraint of the wrong shape, a bad gain or ``on_singular``.
    """

    name = "extended_jacobian"
    ENDS_STEP = True

    def __init__(self, robot: Robot, *, constraint: Constraint | Mapping[str, ArrayLike] | None = None,
                 kx: float = 50.0, kf: float = 50.0, kv: float = 60.0, det_tol: float = 1e-6,
                 on_singular: str = "raise", **kwargs) -> None:
        super().__init__(robot, kv=kv, **kwargs)
        n = robot.nv
        if n < 4:
            raise ControllerInputError(f"extended_jacobian needs a redundant arm (n >= 4 joints for the 3-D task); "
                                       f"this arm has {n}")
        self.constraint = default_synergy(robot) if constraint is None else as_constraint(n, constraint)
        f, jf = self.constraint(np.zeros((1, n)))  # a probe at q = 0: shapes and finiteness
        f, jf = check_finite("synergy f(q)", f), check_finite("synergy df/dq", jf)
        if f.shape != (1, n - 3) or jf.shape != (1, n - 3, n):
            raise ControllerInputError(
                f"constraint must give f (B, {n - 3}) and df/dq (B, {n - 3}, {n}); got {f.shape}, {jf.shape}")
        self.kx, self.kf = check_gain("kx", kx), check_gain("kf", kf)
        self.det_tol = check_gain("det_tol", det_tol)
        if not isinstance(on_singular, str) or on_singular not in ON_SINGULAR:  # an array: elementwise
            raise ControllerInputError(f"on_singular must be one of {list(ON_SINGULAR)}, got {on_singular!r}")
        self.on_singular = on_singular
        self._shift: NDArray | None = None  # s, the barrier's shift of the synergy rows (module docstring)
        self._restart = np.zeros(0, dtype=np.int64)  # members whose s starts again at f at the next call
        self._linear: tuple | None = None  # a LinearSynergy's arrays as the kernel reads them (see _synergy)

    def reset(self, ids: NDArray | None = None) -> None:
        """Forget the barrier's shift s of the synergy rows (of members ``ids`` only, when given)."""
        if ids is None or self._shift is None:
            self._shift, self._restart = None, np.zeros(0, dtype=np.int64)
        else:
            self._restart = np.union1d(self._restart, np.asarray(ids, dtype=np.int64))

    def options(self) -> dict[str, Any]:
        """:meth:`Controller.options` plus the constraint, the gains and ``det_tol``.

        A :class:`LinearSynergy` (the default included) is ``{"matrix": A, "offset": b}``; any
        other callable is named ``"module:qualname"``, which :func:`~arm4dof.controllers.make`
        cannot rebuild.
        """
        c = self.constraint
        named = f"{getattr(c, '__module__', '?')}:{getattr(c, '__qualname__', type(c).__qualname__)}"
        return {**super().options(), "constraint": c.options() if isinstance(c, LinearSynergy) else named,
                "kx": self.kx, "kf": self.kf, "det_tol": self.det_tol, "on_singular": self.on_singular}

    def _jdot_f_qd(self, q: NDArray, qd: NDArray, qd_r: NDArray, eps: float = 1e-6) -> NDArray:
        """(d/dt df/dq) qd_r of a callable constraint, ``(B, l)`` C-ordered: d/dt df/dq along the arm's motion qd
        by a central difference, as Jdot is the task rows' derivative along qd."""
        _, jp = self.constraint(q + eps * qd)
        _, jm = self.constraint(q - eps * qd)
        return np.ascontiguousarray(np.einsum("bln,bn->bl", (jp - jm) / (2 * eps), qd_r), dtype=np.float64)

    def _synergy(self, state: State) -> tuple[NDArray, NDArray, NDArray, Callable[[NDArray], NDArray] | None]:
        """How the kernel gets the synergy: ``(df/dq, f, b, curvature)`` (see controllers/_extended_jacobian.pyx).

        A :class:`LinearSynergy`: A ``(1, l, n)`` for every member, f = A q - b computed in the kernel (``f``
        has no rows) and no curvature, (d/dt df/dq) qd_r being exactly 0. Another callable: its f ``(B, l)``
        and df/dq ``(B, l, n)`` at the state's q, and :meth:`_jdot_f_qd` at that q as the curvature.
        """
        c = self.constraint
        if type(c) is LinearSynergy:
            found = self._linear
            if found is None or found[0] is not c:
                a = np.ascontiguousarray(c.matrix, dtype=np.float64)
                found = self._linear = (c, a[None], np.empty((0, a.shape[0])),
                                        np.ascontiguousarray(c.offset, dtype=np.float64))
            return found[1], found[2], found[3], None
        q = state.q
        f, jf = c(q)
        as_c = np.ascontiguousarray
        # f without rows (B = 0) is the kernel's "f = A q - b": then a b of l zeros, which no member reads
        offset = _NONE_1D if state.batch_size else np.zeros(np.shape(jf)[1])
        curvature = lambda qd_r: self._jdot_f_qd(q, state.qd, qd_r)  # noqa: E731
        return as_c(jf, dtype=np.float64), as_c(f, dtype=np.float64), offset, curvature

    def start_velocity(self, state: State, ref: Reference) -> NDArray:
        """qd0 = J_EXT^-1 [xd_ref(-h/2); 0] (eq 19): the start velocity that keeps f(q) = 0 (damped where
        J_EXT is singular, see ``on_singular``)."""
        synergy, b = self._synergy(state)[0], state.batch_size
        xd = np.broadcast_to(ref.lagged_velocity(self.robot.timestep_s), state.tip_m.shape)
        rhs = np.ascontiguousarray(np.concatenate([xd, np.zeros((b, synergy.shape[1]))], axis=1), dtype=np.float64)
        args = (state.buffer, state.layout.offsets(b), synergy)
        x, near, det = _kernel.solve(*args, _NO_DAMPING, rhs, self.det_tol)
        if x is None:
            x = _kernel.solve(*args, self._singular(state, synergy, near, det), rhs, self.det_tol)[0]
        return x

    def _singular(self, state: State, synergy: NDArray, near: NDArray, det: NDArray) -> NDArray:
        """lambda^2 per member, ``(B,)``, for a batch with singular members ``near`` (|det J_EXT| < det_tol or
        det = 0): :meth:`_damping` there, 0 elsewhere.

        Raises:
            SingularJacobianError: Unless ``on_singular`` is ``"damp"``.
        """
        if self.on_singular == "raise":
            i = int(np.argmin(np.abs(det)))
            raise SingularJacobianError(
                f"det J_EXT = {det[i]:.3g} (|det| < {self.det_tol:g}) at q = {np.round(state.q[i], 4).tolist()}:"
                " the synergy constraint and the task are dependent here (eq 19)")
        damping = np.zeros(state.batch_size)
        j_ext = _kernel.extended(state.buffer, state.layout.offsets(state.batch_size), synergy, state.batch_size)
        damping[near] = self._damping(j_ext[near])
        return damping

    def _damping(self, j_ext: NDArray) -> NDArray:
        """lambda^2 = (1 - (sigma / threshold)^2) max_damping^2 for singular ``(k, n, n)`` J_EXT, > 0.

        sigma is J_EXT's smallest singular value (numpy's SVD: the documented path of the rare singular
        members, which the kernel then solves damped); the threshold is ``sr_threshold``, raised to
        ``det_tol^(1/n)`` if that is larger: |det| >= sigma^n, so every J_EXT this is called for
        has sigma below it, and a damping > 0.
        """
        n = j_ext.shape[-1]
        sigma = np.linalg.svd(j_ext, compute_uv=False)[:, -1]
        threshold = max(self.pinv.threshold, self.det_tol ** (1.0 / n))
        return np.clip(1.0 - (sigma / threshold) ** 2, 1e-12, 1.0) * self.pinv.max_damping**2

    def resolve(self, state: State, ref: Reference) -> Resolution:
        """Solve eq 19 for qd_r and its time derivative in one kernel call (two where J_EXT is singular
        and ``on_singular`` is ``"damp"``: the second with the singular members' lambda^2)."""
        return self._resolve(state, ref)[0]

    def _resolve(self, state: State, ref: Reference, drive: bool = False) -> tuple[Resolution, tuple]:
        """:meth:`resolve`, and with ``drive`` the end of the step from the same (last) call (``ENDS_STEP``)."""
        synergy, f, offset, curvature = self._synergy(state)
        b, l = state.batch_size, synergy.shape[1]
        cost, shift, fresh = optional_rows(self.limit_cost(state)), NO_ARRAY, False
        if cost.shape[0]:  # the barrier moves the synergy's manifold: f -> f - s, ds/dt = -y (module docstring)
            shift = self._shift
            if shift is None or shift.shape != (b, l):
                shift, fresh = np.empty((b, l)), True  # s starts at f: the manifold through the start pose
            elif self._restart.size:  # so for the members restarted alone (a vector env's autoreset)
                fresh = np.zeros(b, dtype=bool)
                fresh[self._restart] = True
        if self._restart.size:  # asked for once: the next call goes on from this one's shift
            self._restart = self._restart[:0]
        args = (state.buffer, state.layout.offsets(b), *ref.rows(), synergy, f, offset, curvature)
        gains = (self.robot.timestep_s, self.kx, self.kf, self.det_tol, self.drive_args(True) if drive else None)
        out = _kernel.resolve(*args, _NO_DAMPING, cost, shift, fresh, *gains)
        if out[0] is None:  # out[3:] = (near, det): nothing done yet, the shift untouched
            out = _kernel.resolve(*args, self._singular(state, synergy, *out[3:]), cost, shift, fresh, *gains)
        qd_r, qdd_r, criterion, damping, _, *end = out
        if cost.shape[0]:
            self._shift = shift
        return Resolution(state.q, qd_r, qdd_r, criterion, damping, True), tuple(end)  # by position: built every step
