"""The paper's joint motion without dynamics: qd = J_W^PI xd_ref(t) integrated by RK4 (eqs 36, 50).

This is what the velocity criterion asks for before any motor, controller or step of MuJoCo's
integrator enters: the reach's joint path as the paper's section 3.2 defines it. It uses
MuJoCo only for the kinematics J(q) (``mj_jacSite``), numpy for J_W^PI =
W^-1 J^T (J W^-1 J^T)^-1, and its own W = w w^T + S (eq 97, w = 1) from S typed in here
(:data:`S_KG_M2`), so it shares no code with the controllers' weights, pseudoinverse or loop;
``arm4dof paper`` compares the closed loop's q(T) with it.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from arm4dof.controllers.robot import Robot
from arm4dof.envs.core.trajectory import HumanLikeReach

__all__ = ["S_KG_M2", "kinematic_q_final", "pinv_velocity"]

#: diag S of eq 96 [kg m^2]: ``"model"`` from Table 1's three 1 kg, 1 m thin rods at q = 0
#: (a_11 = 8/3 ... a_44 = 1/3: m L^2 / 3 per rod about its end plus the parallel-axis terms), and
#: ``"paper"`` as printed, whose a_22 is 49/12 (docs/paper-notes.md).
S_KG_M2 = {"model": (8 / 3, 5 / 3, 4 / 3, 1 / 3), "paper": (8 / 3, 49 / 12, 4 / 3, 1 / 3)}


def pinv_velocity(model: mujoco.MjModel, data: mujoco.MjData, site_id: int, q: NDArray, weight_inv: NDArray,
                  xd: NDArray) -> NDArray:
    """qd = W^-1 J^T (J W^-1 J^T)^-1 xd at configuration ``q`` (eq 36 applied to eq 50)."""
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    jac = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jac, None, site_id)
    wj = weight_inv @ jac.T
    return wj @ np.linalg.solve(jac @ wj, xd)


def kinematic_q_final(model: mujoco.MjModel, *, weights: str = "model", q0_rad: NDArray | None = None,
                      reach: HumanLikeReach | None = None, until_s: float | None = None, steps: int = 400) -> NDArray:
    """q(until_s) [rad] (default q(T)) of qd = J_W^PI xd_ref(t) from ``q0_rad`` (default qpos0, where
    the tip is at x0), RK4 with ``steps`` steps, along the reach (default the paper's eqs 90-91,
    T = 1 s), W of eq 97 with the named S of :data:`S_KG_M2` (the paper's 4-DOF arm only)."""
    robot, data = Robot(model), mujoco.MjData(model)
    reach = reach or HumanLikeReach()
    weight_inv = np.linalg.inv(np.ones((4, 4)) + np.diag(S_KG_M2[weights]))
    q = np.array(model.qpos0 if q0_rad is None else q0_rad, dtype=float)
    h = float(reach.duration_s if until_s is None else until_s) / steps

    # xd_ref at every time RK4 asks for, in one call of the reach: t_k, t_k + h/2 and t_k + h.
    t_k = np.arange(steps) * h
    xd_start, xd_mid, xd_end = (np.asarray(reach(t)[1], dtype=float) for t in (t_k, t_k + h / 2, t_k + h))

    def f(q_now: NDArray, xd: NDArray) -> NDArray:
        return pinv_velocity(model, data, robot.site_id, q_now, weight_inv, xd)

    for k in range(steps):
        k1 = f(q, xd_start[k])
        k2 = f(q + h / 2 * k1, xd_mid[k])
        k3 = f(q + h / 2 * k2, xd_mid[k])
        k4 = f(q + h * k3, xd_end[k])
        q = q + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return q
