"""The scene around the arm: nothing collides, the floor is out of reach, the camera frames the reach."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from arm4dof.assets import load_model
from arm4dof.envs.core.trajectory import HumanLikeReach


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return load_model()


def test_no_geom_can_collide(model: mujoco.MjModel) -> None:
    # Contacts would double the step cost and the reach touches nothing.
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)


def test_floor_is_out_of_reach(model: mujoco.MjModel) -> None:
    floor_z = model.geom_pos[model.geom("floor").id, 2]
    reach_bound_m = 3.0  # three 1 m segments from the origin
    assert floor_z < -reach_bound_m
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for q in rng.uniform(-np.pi, np.pi, (500, model.nq)):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        assert data.site_xpos[0, 2] > floor_z and data.xpos[1:, 2].min() > floor_z


def _pixel(model: mujoco.MjModel, data: mujoco.MjData, cam: int, point: np.ndarray,
           width: int, height: int) -> np.ndarray:
    """Pinhole projection of a world point into camera ``cam`` (MuJoCo looks along -z)."""
    local = data.cam_xmat[cam].reshape(3, 3).T @ (point - data.cam_xpos[cam])
    assert local[2] < 0, "point behind the camera"
    f = 0.5 * height / np.tan(np.deg2rad(model.cam_fovy[cam]) / 2)
    return np.array([width / 2 + f * local[0] / -local[2], height / 2 - f * local[1] / -local[2]])


def test_reach_camera_frames_the_whole_reach(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam, (w, h) = model.camera("reach").id, (640, 480)
    path = HumanLikeReach()(np.linspace(0, 1, 101))[0]
    points = np.vstack([path, [[0, 0, 0], [0, 1, 0], [0, 1, 1], [1, 1, 1]]])  # tip path and arm at q=0
    px = np.array([_pixel(model, data, cam, p, w, h) for p in points])
    assert np.all((px[:, 0] > 0.05 * w) & (px[:, 0] < 0.95 * w)), px
    assert np.all((px[:, 1] > 0.05 * h) & (px[:, 1] < 0.95 * h)), px
