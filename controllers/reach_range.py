"""The shell of distances from an arm's base that its task site can take, searched once per geometry.

:attr:`Robot.reach_range_m <arm4dof.controllers.robot.Robot.reach_range_m>` reads it; a campaign's
runs of one arm, whatever their motors, share one search in a process.
"""

from __future__ import annotations

import hashlib
import math

import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = ["geometry_key", "reach_range"]


def reach_range(model: mujoco.MjModel, site_id: int, qpos_index: NDArray, base_m: NDArray,
                reach_m: float) -> tuple[float, float]:
    """The least and the greatest distance of site ``site_id`` from ``base_m`` [m] over the joints' ranges
    (:func:`_distance_range`; ``qpos_index`` the joints' qpos entries, ``reach_m`` the chain's bound), kept
    by (the model's geometry, the site): the same arm in each run of a process is searched once."""
    key = (geometry_key(model), site_id)
    if key not in _REACH_RANGES:
        _REACH_RANGES[key] = _distance_range(model, site_id, qpos_index, base_m, reach_m)
    return _REACH_RANGES[key]


#: :attr:`Robot.reach_range_m` by (the model's geometry, site): deterministic, and 0.02-0.1 s to search.
_REACH_RANGES: dict[tuple[bytes, int], tuple[float, float]] = {}

#: The model fields the search reads, through ``mj_kinematics``, ``mj_comPos`` and ``mj_jacSite``: the kinematic
#: tree, the joints and their ranges, the sites and the bodies' inertial frames. Motors (gains, force and control
#: ranges) are not among them, so models that differ only in their motors share one search.
_GEOMETRY_FIELDS = ("body_parentid", "body_rootid", "body_pos", "body_quat", "body_ipos", "body_iquat", "body_mass",
                    "body_jntnum", "body_jntadr", "jnt_type", "jnt_bodyid", "jnt_pos", "jnt_axis", "jnt_qposadr",
                    "jnt_dofadr", "jnt_limited", "jnt_range", "dof_jntid", "dof_bodyid", "qpos0", "site_bodyid",
                    "site_pos", "site_quat")


def geometry_key(model: mujoco.MjModel) -> bytes:
    """A digest of the fields of :data:`_GEOMETRY_FIELDS`, as a key."""
    digest = hashlib.blake2b(digest_size=20)
    for name in _GEOMETRY_FIELDS:
        value = np.ascontiguousarray(getattr(model, name))
        digest.update(f"{name}:{value.dtype}:{value.shape}".encode())
        digest.update(value.tobytes())
    return digest.digest()


def _distance_range(m: mujoco.MjModel, site_id: int, qpos_index: NDArray, base_m: NDArray, reach_m: float,
                    samples: int = 4096, refine: int = 8, steps: int = 60) -> tuple[float, float]:
    """The least and greatest |p(q) - base| [m]: sampled extremes of |p(q) - base|, refined by gradient steps."""
    data = mujoco.MjData(m)
    lo, hi = np.where(m.jnt_limited[:, None], m.jnt_range, [-np.pi, np.pi]).T
    lo, hi = lo[m.dof_jntid], hi[m.dof_jntid]  # one entry per dof (hinges and slides: nq = nv)
    jac = np.zeros((3, m.nv))

    def distance(q: NDArray, grad: bool = False):
        data.qpos[qpos_index] = q
        mujoco.mj_kinematics(m, data)  # site_xpos; the Jacobian's cdof and subtree_com come from mj_comPos
        arm = data.site_xpos[site_id] - base_m
        d = math.sqrt(arm @ arm)  # np.linalg.norm's own sum, without its per-call checks
        if not grad:
            return d
        mujoco.mj_comPos(m, data)
        mujoco.mj_jacSite(m, data, jac, None, site_id)
        return d, (arm @ jac) / max(d, 1e-12)

    qs = np.random.default_rng(0).uniform(lo, hi, (samples, m.nv))
    dists = np.array([distance(q) for q in qs])
    found = []
    for sign, picks in ((1.0, np.argsort(dists)[-refine:]), (-1.0, np.argsort(dists)[:refine])):
        best = dists[picks[-1] if sign > 0 else picks[0]]
        for q in qs[picks]:
            q = q.copy()
            for _ in range(steps):
                d, g = distance(q, grad=True)
                best = max(best, d) if sign > 0 else min(best, d)
                q = np.clip(q + sign * 0.2 * g, lo, hi)
        found.append(best)
    far, near = found
    return max(0.0, near), min(far, reach_m)
