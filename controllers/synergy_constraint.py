"""The synergy constraint f(q) = 0 of eq 13 that the extended Jacobian (eqs 13-20) appends to the task.

A constraint is a callable ``q (B, n) -> (f (B, l), df/dq (B, l, n))`` with l = n - 3 rows, finite wherever
the arm goes (:data:`Constraint`). :class:`LinearSynergy` is the linear case f = A q - b, which the
compiled kernel reads as its arrays; :func:`finger_coupling` builds the paper's q4 = k q3 and
:func:`default_synergy` the rows a model gets when none is given (about its home pose, which lies on
them). :func:`as_constraint` turns a controller's ``constraint`` option into a callable.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Callable

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ControllerInputError, check_finite
from .robot import Robot

__all__ = ["Constraint", "LinearSynergy", "as_constraint", "default_synergy", "finger_coupling", "held_joints"]

#: A synergy constraint: ``q (B, n) -> (f (B, l), df/dq (B, l, n))``.
Constraint = Callable[[NDArray], tuple[NDArray, NDArray]]


@dataclass(frozen=True)
class LinearSynergy:
    """Linear synergy f(q) = A q - b, e.g. the finger-like coupling q4 = k q3.

    Attributes:
        matrix: A, ``(l, n)``.
        offset: b, ``(l,)``.
    """

    matrix: NDArray
    offset: NDArray

    @classmethod
    def of(cls, n: int, matrix: ArrayLike, offset: ArrayLike) -> "LinearSynergy":
        """Validate A ``(n - 3, n)`` and b ``(n - 3,)`` for an n-joint arm.

        Raises:
            ControllerInputError: Naming the part that is not finite or of the wrong shape.
        """
        a, b = check_finite("synergy matrix", matrix), check_finite("synergy offset", offset)
        if a.shape != (n - 3, n) or b.shape != (n - 3,):
            raise ControllerInputError(
                f"synergy matrix must be ({n - 3}, {n}) and offset ({n - 3},); got {a.shape} and {b.shape}")
        return cls(matrix=a, offset=b)

    def options(self) -> dict[str, Any]:
        """``{"matrix": A, "offset": b}`` as lists, the form the controller's ``constraint`` accepts."""
        return {"matrix": np.asarray(self.matrix, dtype=float).tolist(),
                "offset": np.asarray(self.offset, dtype=float).tolist()}

    def __call__(self, q: NDArray) -> tuple[NDArray, NDArray]:
        """Return ``(f, df/dq)`` of shapes ``(B, l)`` and ``(B, l, n)``."""
        f = np.einsum("ln,bn->bl", self.matrix, q) - self.offset
        return f, np.broadcast_to(self.matrix, (q.shape[0], *self.matrix.shape))


def finger_coupling(n: int, *, leader: int, follower: int, ratio: float) -> LinearSynergy:
    """Synergy ``q[follower] = ratio * q[leader]`` (the paper's fingertip joints 3 and 4)."""
    a = np.zeros((1, n))
    a[0, follower], a[0, leader] = 1.0, -float(ratio)
    return LinearSynergy(matrix=a, offset=np.zeros(1))


def default_synergy(robot: Robot, ratio: float = 2.0 / 3.0) -> LinearSynergy:
    """The default l = n - 3 synergy rows (eq 13) about the model's home pose q^0 (its first keyframe, else
    ``qpos0``), which lies on them.

    - n <= 4: the paper's finger-like coupling, row k (k = 4..n) q_k - q_k^0 = ``ratio`` (q_k-1 - q_k-1^0);
      the paper's 4-joint arm (no keyframe, q^0 = 0) gets exactly its one row q4 = (2/3) q3.
    - n > 4: the n - 3 joints the tip needs least at q^0 are held there, q_k = q_k^0, and the other three
      resolve the reach: those three are the first columns a column-pivoted QR of the position Jacobian
      J(q^0) picks (:func:`held_joints`), the best-conditioned 3 x 3 block it finds greedily. The coupling
      above, carried on along a 7-joint chain, asks the wrist to follow the elbow and saturated arm7's
      drives (385 mm behind its default reach).
    """
    n, model = robot.nv, robot.model
    home = (model.key_qpos[0] if model.nkey else model.qpos0)[robot.qpos_index]
    a = np.zeros((n - 3, n))
    if n > 4:
        a[np.arange(n - 3), held_joints(robot, home)] = 1.0
        return LinearSynergy(matrix=a, offset=a @ home)
    for row, k in enumerate(range(3, n)):
        a[row, k], a[row, k - 1] = 1.0, -float(ratio)
    return LinearSynergy(matrix=a, offset=a @ home)


def held_joints(robot: Robot, q_rad: NDArray) -> NDArray:
    """The n - 3 dofs, ascending, that a column-pivoted QR of the tip's position Jacobian at ``q_rad`` ``(n,)``
    picks last (the three it picks first are the ones that span the task best)."""
    data = mujoco.MjData(robot.model)
    data.qpos[robot.qpos_index] = q_rad
    mujoco.mj_kinematics(robot.model, data)
    mujoco.mj_comPos(robot.model, data)
    jac = np.zeros((3, robot.nv))
    mujoco.mj_jacSite(robot.model, data, jac, None, robot.site_id)
    free: list[int] = []
    for _ in range(3):  # QR's column pivoting: the column with the largest part outside the chosen ones' span
        pick = int(np.argmax(np.where(np.isin(np.arange(robot.nv), free), -1.0, np.linalg.norm(jac, axis=0))))
        free.append(pick)
        unit = jac[:, pick] / max(np.linalg.norm(jac[:, pick]), 1e-300)
        jac = jac - np.outer(unit, unit @ jac)
    return np.setdiff1d(np.arange(robot.nv), free)


def as_constraint(n: int, constraint: Any) -> Constraint:
    """``constraint`` as a callable: a ``{"matrix": A, "offset": b}`` mapping becomes its :class:`LinearSynergy`.

    Raises:
        ControllerInputError: On a mapping without exactly those two keys, or a value that is neither.
    """
    if isinstance(constraint, Mapping):
        keys = set(constraint)
        if keys != {"matrix", "offset"}:
            raise ControllerInputError(f"constraint as a mapping needs the keys 'matrix' (A, ({n - 3}, {n})) and "
                                       f"'offset' (b, ({n - 3},)), got {sorted(map(str, keys))}")
        return LinearSynergy.of(n, constraint["matrix"], constraint["offset"])
    if not callable(constraint):
        raise ControllerInputError(f"constraint must be a function q -> (f, df/dq) or {{'matrix': A, 'offset': b}} "
                                   f"with A ({n - 3}, {n}) and b ({n - 3},), got {type(constraint).__name__}")
    return constraint
