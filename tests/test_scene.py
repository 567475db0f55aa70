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


@pytest.mark.parametrize("name", ["arm4dof.xml", "panda.xml"])
def test_the_floor_drawn_in_coarse_quads_looks_as_in_fine_ones(name: str) -> None:
    # The plane's third size only sets how many quads it is drawn with; under a directional light
    # the picture must not depend on it, so the shipped coarse grid (fast in software OpenGL) must
    # give the image of a 0.1 m grid: without shadows (log images, paper.mp4) to within 1 of 255,
    # with them everywhere but a few shadow-map speckles.
    from arm4dof.assets import model_path
    from arm4dof.envs.render.offscreen import GLBackendError, OffscreenRenderer

    shipped = load_model(model_path(name))
    floor = shipped.geom("floor").id
    assert shipped.geom_size[floor, 2] >= 0.5  # coarse, or this test compares a grid with itself
    fine = load_model(model_path(name))
    fine.geom_size[floor, 2] = 0.1
    images = {}
    try:
        for label, model in (("shipped", shipped), ("fine", fine)):
            data = mujoco.MjData(model)
            data.qpos[:] = np.linspace(0.3, -0.6, model.nq)
            mujoco.mj_forward(model, data)
            for shadows in (False, True):
                renderer = OffscreenRenderer(model, width=160, height=120, shadows=shadows, multisample=shadows)
                try:
                    for cam in range(model.ncam):
                        images[label, shadows, cam] = renderer.view(cam).render(data).astype(int)
                finally:
                    renderer.close()
    except GLBackendError as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"no GL backend: {exc}")
    for (label, shadows, cam), image in images.items():
        if label == "fine":
            diff = np.abs(images["shipped", shadows, cam] - image).max(axis=-1)
            assert diff.max() <= 1 if not shadows else (diff > 4).mean() < 0.005, (name, shadows, cam)
