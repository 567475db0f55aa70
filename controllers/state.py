"""Kinematic and dynamic state of an arm, built from MuJoCo, batched over a leading axis.

A :class:`State` holds everything one control step needs. It is built either
from an ``MjData`` (a batch of one, with ``mj_fullM``, ``mj_jacSite`` and
``mj_jacDot``) or from the bound fields of a ``mujoco.batch.Batch`` (dense M
from the sparse rows, J and Jdot from ``cdof``/``cdof_dot``). Both builders give
the same numbers; the controllers never know which one ran.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from .robot import Robot

__all__ = ["State", "BATCH_FIELDS"]

#: Batch fields the batch builder reads; bind them all before the first step.
BATCH_FIELDS = (
    "time", "qpos", "qvel", "act", "M", "qfrc_bias", "qfrc_passive",
    "cdof", "cdof_dot", "site_xpos", "subtree_com",
)


def _levi_civita() -> NDArray:
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    return eps


#: ``v @ _SKEW`` is C(v) flattened, the (3, 3) matrix with ``a @ C(v) = a x v`` for row vectors a:
#: C[j, i] = eps_ijk v_k.
_SKEW = np.ascontiguousarray(_levi_civita().transpose(2, 1, 0)).reshape(3, 9)
#: ``offset @ _TWIST + _TWIST_ONE`` is the (6, 3) matrix [[C(offset)], [I]] flattened: a cdof row
#: (angular, linear) times it is the translational velocity of the point at ``offset``,
#: ``linear + angular x offset``.
_TWIST = np.concatenate([_SKEW, np.zeros((3, 9))], axis=1)
_TWIST_ONE = np.concatenate([np.zeros(9), np.eye(3).ravel()])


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
    def from_batch(cls, robot: Robot, fields: dict[str, NDArray]) -> "State":
        """Build from ``{name: Batch.bind(name)}`` for every name in :data:`BATCH_FIELDS`."""
        # A handful of whole-batch operations per field: at large B a control step pays per
        # numpy call, and batched matmuls of the small matrices beat elementwise cross products.
        b, n = fields["M"].shape[0], robot.model.nv
        rows = fields["M"]
        if robot.dense_mass_padded:  # entries outside the sparsity structure read a column of zeros
            rows = np.concatenate([rows, np.zeros((b, 1))], axis=1)
        mass = rows[:, robot.dense_mass_index].reshape(b, n, n)
        p = fields["site_xpos"][:, robot.site_id]
        offset = p - fields["subtree_com"][:, robot.site_root]
        cdof, cdof_dot, qd = fields["cdof"], fields["cdof_dot"], fields["qvel"]
        # J^T rows: cdof_linear + cdof_angular x offset, so J = [[C(offset)], [I]]^T cdof^T.
        twist_t = (offset @ _TWIST + _TWIST_ONE).reshape(b, 6, 3).swapaxes(1, 2)
        jac = twist_t @ cdof.swapaxes(1, 2)
        if robot.site_dof_masked:  # dofs that do not move the site
            jac *= robot.site_dof_mask
        p_dot = np.einsum("bij,bj->bi", jac, qd)
        # Jdot^T rows: cdof_dot_linear + cdof_dot_angular x offset + cdof_angular x p_dot.
        jac_dot = twist_t @ cdof_dot.swapaxes(1, 2)
        jac_dot += (p_dot @ _SKEW).reshape(b, 3, 3).swapaxes(1, 2) @ cdof[..., :3].swapaxes(1, 2)
        if robot.site_dof_masked:
            jac_dot *= robot.site_dof_mask
        state = cls(
            time_s=np.array(fields["time"], dtype=float).reshape(-1),
            q=fields["qpos"][:, robot.qpos_index], qd=np.array(qd),  # an index array: already a copy
            current_a=robot.currents(fields["act"]), mass=mass, jac=jac, jac_dot=jac_dot,
            bias_nm=np.array(fields["qfrc_bias"]), passive_nm=np.array(fields["qfrc_passive"]),
            tip_m=np.array(p),
        )
        # J qd of these J and qd, kept outside the dataclass fields: ``dataclasses.replace``
        # builds a new State without it, whose property then recomputes it from its own fields.
        object.__setattr__(state, "_tip_velocity", p_dot)
        return state
