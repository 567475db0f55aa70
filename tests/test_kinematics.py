"""Site H against the paper's direct kinematics (eq 89) and its Jacobian (eq 92).

The closed form of eq 89 is typed in from the paper; NOTES.md records that it
agrees with eqs 75-88. The printed Jacobian (eqs 93-95) has misprints, so
``mj_jacSite`` is checked against central differences of eq 89 instead.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest


def paper_tip_m(q: np.ndarray) -> np.ndarray:
    """x_H, y_H, z_H of eq 89, as printed."""
    s1, s2, s3, s4 = np.sin(q)
    c1, c2, c3, c4 = np.cos(q)
    x = -s1 + s1 * s3 + c1 * c3 * s2 + c1 * c4 * c2 + s4 * c1 * s2 * s3 - s4 * s1 * c3
    y = c1 - c1 * s3 + s1 * s2 * c3 + s1 * c2 * c4 + s4 * c1 * c3 + s4 * s1 * s2 * s3
    z = c2 * c3 + c2 * s4 * s3 - s2 * c4
    return np.array([x, y, z])


def _site(model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    jac = np.zeros((3, model.nv))
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "H")
    mujoco.mj_jacSite(model, data, jac, None, sid)
    return data.site_xpos[sid].copy(), jac


def test_tip_at_q0_is_the_start_point(arm):
    pos, _ = _site(arm, mujoco.MjData(arm), np.zeros(4))
    np.testing.assert_allclose(pos, [1.0, 1.0, 1.0], atol=1e-12)


def test_joint_names_and_axes(arm):
    names = [arm.joint(j).name for j in range(arm.njnt)]
    assert names == ["q1", "q2", "q3", "q4"]
    assert all(t == mujoco.mjtJoint.mjJNT_HINGE for t in arm.jnt_type)
    # Table 1 / eqs 76-85: e1 = z, e2 = y, e3 = x, e4 = z, each in its own body frame.
    np.testing.assert_array_equal(arm.jnt_axis, np.array([[0, 0, 1], [0, 1, 0], [1, 0, 0], [0, 0, 1]]))


def test_site_follows_eq89(arm):
    rng = np.random.default_rng(1)
    data = mujoco.MjData(arm)
    worst = 0.0
    for q in rng.uniform(-np.pi, np.pi, (200, 4)):
        pos, _ = _site(arm, data, q)
        worst = max(worst, np.max(np.abs(pos - paper_tip_m(q))))
    assert worst <= 1e-9


@pytest.mark.parametrize("seed", range(5))
def test_jacobian_matches_finite_differences_of_eq89(arm, seed):
    rng = np.random.default_rng(100 + seed)
    data = mujoco.MjData(arm)
    step = 1e-6
    for q in rng.uniform(-np.pi, np.pi, (30, 4)):
        _, jac = _site(arm, data, q)
        fd = np.column_stack([(paper_tip_m(q + e) - paper_tip_m(q - e)) / (2 * step) for e in np.eye(4) * step])
        assert np.max(np.abs(jac - fd)) <= 1e-6
