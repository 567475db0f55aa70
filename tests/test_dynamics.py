"""The arm's dynamics against hand-written rigid-body truth (eqs 2-8 and 12).

- M(0), minus the motors' reflected inertia N^2 I (eqs 10-11), against the
  thin-rod model of Table 1 computed here from geometry alone (eqs 4-6).
- sum Gamma_ab,g qd^a qd^b (eq 5) against MuJoCo's velocity-dependent bias.
- Eq 12: sup |gravity torque| against its closed form, and h > g.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from arm4dof.controllers.dynamics import Covariant
from arm4dof.controllers.robot import Robot

G = 9.81
EX, EY, EZ = np.eye(3)

# The arm at q = 0, written from Table 1 and eq 88 (not read from the model):
# joint axes and a point on each, in the world frame.
AXES = [(EZ, np.zeros(3)), (EY, np.zeros(3)), (EX, np.array([0, 1.0, 0])), (EZ, np.array([0, 1.0, 1]))]
# Rods: (mass [kg], length [m], centre of mass, unit axis along the rod, joints that move it).
RODS = [
    (1.0, 1.0, np.array([0, 0.5, 0]), EY, (0, 1)),
    (1.0, 1.0, np.array([0, 1.0, 0.5]), EZ, (0, 1, 2)),
    (1.0, 1.0, np.array([0.5, 1.0, 1]), EX, (0, 1, 2, 3)),
]


def thin_rod_mass_matrix() -> np.ndarray:
    """M(0) = sum_rods m Jv^T Jv + Jw^T I Jw with I = m L^2/12 (1 - u u^T) about the centre."""
    out = np.zeros((4, 4))
    for mass, length, com, u, moved_by in RODS:
        jv, jw = np.zeros((3, 4)), np.zeros((3, 4))
        for j in moved_by:
            axis, point = AXES[j]
            jv[:, j] = np.cross(axis, com - point)
            jw[:, j] = axis
        inertia = mass * length**2 / 12 * (np.eye(3) - np.outer(u, u))
        out += mass * jv.T @ jv + jw.T @ inertia @ jw
    return out


@pytest.fixture(scope="module")
def cov(arm) -> Covariant:
    return Covariant(Robot(arm))


def test_mass_matrix_at_zero_is_the_thin_rod_model(arm):
    data = mujoco.MjData(arm)
    mujoco.mj_forward(arm, data)
    full = np.zeros((4, 4))
    mujoco.mj_fullM(arm, data, full)
    rotors = np.zeros(4)
    rotors[arm.actuator_trnid[:, 0]] = arm.actuator_gear[:, 0] ** 2 * arm.actuator_armature
    # The model's rods carry a 1e-12 kg m^2 axial moment (MuJoCo refuses an exactly zero
    # principal moment); it enters M at most as 3e-12, far below the 1e-9 tolerance.
    np.testing.assert_allclose(full - np.diag(rotors), thin_rod_mass_matrix(), rtol=0, atol=1e-9)
    # And the diagonal is the thin-rod S of NOTES.md (not the paper's 49/12 for a22).
    np.testing.assert_allclose(np.diag(thin_rod_mass_matrix()), [8 / 3, 5 / 3, 4 / 3, 1 / 3], atol=1e-15)


def test_metric_without_rotors_matches(cov):
    np.testing.assert_allclose(cov.metric(np.zeros(4), with_rotors=False), thin_rod_mass_matrix(), atol=1e-9)


def test_christoffel_velocity_forces_match_mujoco_bias(arm, cov):
    rng = np.random.default_rng(7)
    data = mujoco.MjData(arm)

    def bias(q, qd):
        data.qpos[:], data.qvel[:] = q, qd
        mujoco.mj_forward(arm, data)
        return data.qfrc_bias.copy()

    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 4)
        qd = rng.uniform(-3, 3, 4)
        expected = bias(q, qd) - bias(q, np.zeros(4))
        got = cov.velocity_forces(q, qd)
        assert np.linalg.norm(got - expected) <= 1e-6 * np.linalg.norm(expected)


def test_eq12_sup_gravity_torques_are_the_closed_form(cov):
    # Gravity torque about a unit axis a through p: tau = g (a x e_z) . c, with c the first
    # moment of the distal mass about p. |a x e_z| <= 1, with equality for a horizontal axis.
    # - Joint 1: a = e_z, so tau = 0 everywhere.
    # - Joint 2 (axis y' = Rz(q1) e_y, always horizontal): in segment 2's frame the distal
    #   first moment off the axis is (x, z) = (0.5 c4, 1.5 c3 + 0.5 s3 s4) [segment 2 lies
    #   on the axis], and rotating by q2 turns it freely, so sup = g max |(x, z)|; maximising
    #   over q3 gives 0.25 c4^2 + 2.25 + 0.25 s4^2 = 2.5 for every q4: sup = g sqrt(1.5^2 + 0.5^2).
    # - Joint 3 (axis x of segment 2, horizontal when q2 = 0): the first moment off the axis
    #   is (y, z) = (0.5 s4, 1.5) before Rx(q3), max norm sqrt(2.5) at q4 = pi/2: same sup.
    # - Joint 4 (axis z of segment 3, horizontal for q3 = pi/2): segment 4's centre is 0.5 m
    #   from the axis: sup = 0.5 g.
    expected = np.array([0.0, G * np.hypot(1.5, 0.5), G * np.hypot(1.5, 0.5), 0.5 * G])
    c = cov.controllability()
    np.testing.assert_allclose(c.sup_noncontrol_nm, expected, rtol=1e-6, atol=1e-9)
    assert np.all(c.margin_nm > 0) and c.holds


def test_eq12_limit_is_gear_times_motor_current_limit(arm, cov):
    # h = N K i_max, with K = sqrt(Kt Ke) and the 5 A current limit of the drive.
    k = np.sqrt(0.0603 * 0.0604)
    np.testing.assert_allclose(cov.controllability().limit_nm, 156 * k * 5.0, rtol=1e-12)
