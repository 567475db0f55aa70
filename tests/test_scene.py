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


def _images(model: mujoco.MjModel, *, width: int, height: int) -> dict:
    """Every camera's image (the free one included) without and with shadows, by (shadows, camera)."""
    from arm4dof.envs.render.offscreen import OffscreenRenderer
    from arm4dof.errors import GLBackendError

    data = mujoco.MjData(model)
    data.qpos[:] = np.linspace(0.3, -0.6, model.nq)
    mujoco.mj_forward(model, data)
    images = {}
    try:
        for shadows in (False, True):
            renderer = OffscreenRenderer(model, width=width, height=height, shadows=shadows, multisample=shadows)
            try:
                for cam in range(-1, model.ncam):
                    view = renderer if cam == -1 else renderer.view(cam)
                    images[shadows, cam] = view.render(data).astype(int)
            finally:
                renderer.close()
    except GLBackendError as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"no GL backend: {exc}")
    return images


@pytest.mark.parametrize("name, width, height", [("arm4dof.xml", 160, 120), ("arm4dof.xml", 640, 480),
                                                 ("panda.xml", 160, 120)])
def test_the_floor_drawn_in_coarse_quads_looks_as_in_the_models_own(name, width, height, monkeypatch) -> None:
    # Under the models' directional lights the renderer draws each floor in 12 quads a side instead of the
    # MJCF's 0.1 m grid (planes.py); the picture must be the one of the model's own grid: without shadows
    # (log images, paper.mp4) to within 1 of 255 but for a few pixels on triangle edges; with shadows and
    # reflections to within 4 (a fifth of the top camera's floor is 2-4 levels off) but for a few shadow-map
    # speckles. The model is left as it was.
    from arm4dof.assets import model_path
    from arm4dof.envs.logs.provenance import model_sha256
    from arm4dof.envs.render import planes

    model = load_model(model_path(name))
    floor, before = model.geom("floor").id, model_sha256(model)
    assert planes.plane_spacing_m(model)[floor] > 2 * model.geom_size[floor, 2]  # coarser, or nothing is tested
    coarse = _images(model, width=width, height=height)
    assert model_sha256(model) == before
    monkeypatch.setattr(planes, "PLANE_QUADS_PER_SIDE", 10**9)  # the model's own grid
    own = _images(model, width=width, height=height)
    for key, image in own.items():
        diff = np.abs(coarse[key] - image).max(axis=-1)
        shadows = key[0]
        assert (diff > (4 if shadows else 1)).mean() < (0.005 if shadows else 1e-4), (name, key)


def test_only_finite_planes_under_directional_light_get_a_coarser_grid() -> None:
    from arm4dof.envs.render.planes import PLANE_QUADS_PER_SIDE, plane_spacing_m

    spec = mujoco.MjSpec.from_string("""<mujoco><worldbody>
      <light directional="true" dir="0 0 -1"/>
      <geom name="floor" type="plane" size="3 1 0.05"/><geom name="sea" type="plane" size="0 0 0.05"/>
      <geom name="coarse" type="plane" size="1 1 2"/><geom name="box" type="box" size="0.1 0.2 0.3"/>
    </worldbody></mujoco>""")
    model = spec.compile()
    spacing = plane_spacing_m(model)
    assert spacing[model.geom("floor").id] == pytest.approx(6.0 / PLANE_QUADS_PER_SIDE)  # the longer side
    for name, value in (("sea", 0.05), ("coarse", 2.0), ("box", 0.3)):  # infinite, coarser already, not a plane
        assert spacing[model.geom(name).id] == value
    spec.worldbody.add_light(type=mujoco.mjtLightType.mjLIGHT_SPOT, pos=[0, 0, 2])
    spotlit = spec.compile()
    np.testing.assert_array_equal(plane_spacing_m(spotlit), spotlit.geom_size[:, 2])
