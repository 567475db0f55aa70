"""Kinematic and dynamic state of an arm, built from MuJoCo, batched over a leading axis.

A :class:`State` holds everything one control step needs. It is built either
from an ``MjData`` (a batch of one, with ``mj_fullM``, ``mj_jacSite`` and
``mj_jacDot``) or from the bound fields of a ``mujoco.batch.Batch`` (dense M
from the sparse rows, J and Jdot from ``cdof``/``cdof_dot``). Both builders give
the same numbers; the controllers never know which one ran.

The controllers trust a State. :func:`check_state` is the check for one built from
arrays that came from outside (an observation, a user's arrays): it names the first
field of the wrong shape or holding NaN or inf.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from .errors import ControllerInputError, check_finite
from .jit import kernel
from .robot import Robot

__all__ = ["State", "BATCH_FIELDS", "check_state"]

#: Batch fields the batch builder reads; bind them all before the first step.
BATCH_FIELDS = (
    "time", "qpos", "qvel", "act", "M", "qfrc_bias", "qfrc_passive",
    "cdof", "cdof_dot", "site_xpos", "subtree_com",
)


@kernel
def _batch_state(fields, dense_index, qpos_index, act_index, site, root, dof_mask):
    """Every :class:`State` array of a batch, in one pass over its simulations.

        M[i, j]      = M_rows[dense_index[i n + j]] (0 outside the sparsity structure)
        J^T row d    = cdof_lin[d] + cdof_ang[d] x o,                    o = p - subtree_com[root]
        Jdot^T row d = cdof_dot_lin[d] + cdof_dot_ang[d] x o + cdof_ang[d] x (J qd)

    ``fields`` is the tuple of :data:`BATCH_FIELDS`, in order; ``act_index`` is -1 for a motor
    without inductance (current 0).
    """
    time, qpos, qvel, act, rows, bias, passive, cdof, cdof_dot, site_xpos, subtree_com = fields
    b, n = qvel.shape
    nnz, n_act = rows.shape[1], act_index.shape[0]
    time_s, q, qd, current = np.empty(b), np.empty((b, n)), np.empty((b, n)), np.empty((b, n_act))
    mass, jac, jac_dot = np.empty((b, n, n)), np.empty((b, 3, n)), np.empty((b, 3, n))
    bias_nm, passive_nm, tip, tip_vel = np.empty((b, n)), np.empty((b, n)), np.empty((b, 3)), np.empty((b, 3))
    for s in range(b):
        time_s[s] = time[s]
        for d in range(n):
            q[s, d], qd[s, d] = qpos[s, qpos_index[d]], qvel[s, d]
            bias_nm[s, d], passive_nm[s, d] = bias[s, d], passive[s, d]
        for a in range(n_act):
            current[s, a] = act[s, act_index[a]] if act_index[a] >= 0 else 0.0
        for k in range(n * n):
            mass[s, k // n, k % n] = rows[s, dense_index[k]] if dense_index[k] < nnz else 0.0
        p0, p1, p2 = site_xpos[s, site, 0], site_xpos[s, site, 1], site_xpos[s, site, 2]
        o0, o1, o2 = p0 - subtree_com[s, root, 0], p1 - subtree_com[s, root, 1], p2 - subtree_com[s, root, 2]
        v0 = v1 = v2 = 0.0
        for d in range(n):
            w0, w1, w2 = cdof[s, d, 0], cdof[s, d, 1], cdof[s, d, 2]
            j0 = (cdof[s, d, 3] + (w1 * o2 - w2 * o1)) * dof_mask[d]
            j1 = (cdof[s, d, 4] + (w2 * o0 - w0 * o2)) * dof_mask[d]
            j2 = (cdof[s, d, 5] + (w0 * o1 - w1 * o0)) * dof_mask[d]
            jac[s, 0, d], jac[s, 1, d], jac[s, 2, d] = j0, j1, j2
            v0 += j0 * qd[s, d]
            v1 += j1 * qd[s, d]
            v2 += j2 * qd[s, d]
        for d in range(n):
            w0, w1, w2 = cdof[s, d, 0], cdof[s, d, 1], cdof[s, d, 2]
            a0, a1, a2 = cdof_dot[s, d, 0], cdof_dot[s, d, 1], cdof_dot[s, d, 2]
            jac_dot[s, 0, d] = (cdof_dot[s, d, 3] + (a1 * o2 - a2 * o1) + (w1 * v2 - w2 * v1)) * dof_mask[d]
            jac_dot[s, 1, d] = (cdof_dot[s, d, 4] + (a2 * o0 - a0 * o2) + (w2 * v0 - w0 * v2)) * dof_mask[d]
            jac_dot[s, 2, d] = (cdof_dot[s, d, 5] + (a0 * o1 - a1 * o0) + (w0 * v1 - w1 * v0)) * dof_mask[d]
        tip[s, 0], tip[s, 1], tip[s, 2] = p0, p1, p2
        tip_vel[s, 0], tip_vel[s, 1], tip_vel[s, 2] = v0, v1, v2
    return time_s, q, qd, current, mass, jac, jac_dot, bias_nm, passive_nm, tip, tip_vel


@dataclass(frozen=True)
class State:
    """Arm state at one instant, every array with a leading batch axis B.

    Attributes:
        time_s: Simulation time [s], ``(B,)``.
        q: Joint angles [rad], ``(B, n)``.
        qd: Joint velocities [rad/s], ``(B, n)``.
        current_a: Motor currents [A], ``(B, n_act)`` (zeros without inductance).
        mass: Joint-space inertia M = a_ab (eq 4), armature included [kg m^2], ``(B, n, n)``.
        jac: Translational site Jacobian J [m/rad], ``(B, 3, n)``.
        jac_dot: Its time derivative [m/(rad s)], ``(B, 3, n)``.
        bias_nm: ``qfrc_bias``: Coriolis/centrifugal plus gravity [N m], ``(B, n)``.
        passive_nm: ``qfrc_passive``: damping and springs [N m], ``(B, n)``.
        tip_m: Site position [m], ``(B, 3)``.
    """

    time_s: NDArray
    q: NDArray
    qd: NDArray
    current_a: NDArray
    mass: NDArray
    jac: NDArray
    jac_dot: NDArray
    bias_nm: NDArray
    passive_nm: NDArray
    tip_m: NDArray

    @property
    def batch_size(self) -> int:
        """Number of simulations B."""
        return self.q.shape[0]

    @property
    def tip_velocity_m_s(self) -> NDArray:
        """Site velocity J qd [m/s], ``(B, 3)``."""
        cached = self.__dict__.get("_tip_velocity")  # set by from_batch, which computes J qd anyway
        if cached is not None:
            return cached
        return np.einsum("bij,bj->bi", self.jac, self.qd)

    @property
    def jac_dot_qd(self) -> NDArray:
        """Jdot qd [m/s^2], the velocity part of the tip acceleration, ``(B, 3)``."""
        return np.einsum("bij,bj->bi", self.jac_dot, self.qd)

    @classmethod
    def from_data(cls, robot: Robot, data: mujoco.MjData) -> "State":
        """Build a batch of one from an ``MjData`` whose position and velocity stages are current."""
        m, n = robot.model, robot.model.nv
        mass = np.zeros((n, n))
        mujoco.mj_fullM(m, data, mass)
        jac, jac_dot = np.zeros((3, n)), np.zeros((3, n))
        mujoco.mj_jacSite(m, data, jac, None, robot.site_id)
        mujoco.mj_jacDot(m, data, jac_dot, None, data.site_xpos[robot.site_id], robot.site_body)
        fields = dict(
            time_s=np.array(data.time), q=data.qpos[robot.qpos_index], qd=data.qvel,
            current_a=robot.currents(data.act[None])[0], mass=mass, jac=jac, jac_dot=jac_dot,
            bias_nm=data.qfrc_bias, passive_nm=data.qfrc_passive, tip_m=data.site_xpos[robot.site_id],
        )
        return cls(**{k: np.array(v, dtype=float)[None] for k, v in fields.items()})

    @classmethod
    def from_batch(cls, robot: Robot, fields: dict[str, NDArray] | tuple[NDArray, ...]) -> "State":
        """Build from ``{name: Batch.bind(name)}`` for every name in :data:`BATCH_FIELDS`, or from the
        tuple of those arrays in that order (a stepper keeps it, as its arrays are live).

        Every array comes from one compiled pass over the batch (``_batch_state``), copied out
        of the live fields: M from its sparse rows, J and Jdot from ``cdof`` and ``cdof_dot``
        about the tree's ``subtree_com``, as ``mj_jacSite`` and ``mj_jacDot`` compute them.
        """
        arrays = fields if isinstance(fields, tuple) else tuple(fields[name] for name in BATCH_FIELDS)
        time_s, q, qd, current, mass, jac, jac_dot, bias, passive, tip, tip_vel = _batch_state(
            arrays, robot.dense_mass_index, robot.qpos_index, robot.act_index, robot.site_id, robot.site_root,
            robot.site_dof_mask)
        state = cls(time_s=time_s, q=q, qd=qd, current_a=current, mass=mass, jac=jac, jac_dot=jac_dot,
                    bias_nm=bias, passive_nm=passive, tip_m=tip)
        # J qd of these J and qd, kept outside the dataclass fields: ``dataclasses.replace``
        # builds a new State without it, whose property then recomputes it from its own fields.
        object.__setattr__(state, "_tip_velocity", tip_vel)
        return state


def check_state(robot: Robot, state: State) -> State:
    """Return ``state`` if every field is finite and has its shape for ``robot``; else raise.

    Shapes, with B = ``state.q.shape[0]``, n = ``robot.nv`` and n_act the motors: ``time_s``
    ``(B,)``; ``q``, ``qd``, ``bias_nm``, ``passive_nm`` ``(B, n)``; ``current_a`` ``(B, n_act)``;
    ``mass`` ``(B, n, n)``; ``jac``, ``jac_dot`` ``(B, 3, n)``; ``tip_m`` ``(B, 3)``.

    Raises:
        ControllerInputError: Naming the field (``state.<name>``) that is not finite or of the
            wrong shape, or giving the joint count when ``q`` does not match the robot.
    """
    q = np.asarray(state.q)
    b, n, n_act = q.shape[0] if q.ndim == 2 else -1, robot.nv, robot.gear.size
    if q.shape[-1:] != (n,):
        raise ControllerInputError(f"state has {q.shape[-1] if q.ndim else 0} joints, the robot {n}")
    shapes = {"time_s": (b,), "q": (b, n), "qd": (b, n), "current_a": (b, n_act), "mass": (b, n, n),
              "jac": (b, 3, n), "jac_dot": (b, 3, n), "bias_nm": (b, n), "passive_nm": (b, n), "tip_m": (b, 3)}
    for name, shape in shapes.items():
        value = check_finite(f"state.{name}", getattr(state, name))
        if value.shape != shape:
            raise ControllerInputError(
                f"state.{name} must have shape {shape} for this {n}-joint robot, got {value.shape}")
    return state
