"""Renderers shared across the runs of ``arm4dof paper``, and log images without shadows.

The pool gives the same renderer for the same model contents and view, another for another
view; a recorder leaves a pooled renderer open. Shadows and reflections off change pixels but
not what is drawn where (the arm's silhouette against the background).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from arm4dof.assets import load_model
from arm4dof.envs.render.offscreen import OffscreenRenderer, RendererPool


def _posed(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[:] = [0.3, -0.4, 0.5, 0.2]
    mujoco.mj_forward(model, data)
    return data


def test_the_pool_shares_a_renderer_per_model_contents_and_view() -> None:
    a, b = load_model(), load_model()  # two objects, the same contents
    with RendererPool() as pool:
        first = pool.get(a, width=64, height=48, camera="reach")
        assert pool.get(b, width=64, height=48, camera="reach") is first
        assert pool.get(a, width=64, height=48, camera="top") is not first
        assert pool.get(a, width=64, height=48, camera="reach", shadows=False) is not first
        assert not first.closed
    assert first.closed


def test_images_without_shadows_draw_the_same_arm() -> None:
    model = load_model()
    data = _posed(model)
    with_shadows = OffscreenRenderer(model, width=96, height=72, camera="reach")
    without = OffscreenRenderer(model, width=96, height=72, camera="reach", shadows=False)
    try:
        a, b = with_shadows.render(data).astype(int), without.render(data).astype(int)
    finally:
        with_shadows.close()
        without.close()
    assert np.abs(a - b).sum() > 0  # the shadows are gone
    background = np.median(b.reshape(-1, 3), axis=0)
    arm_a = np.abs(a - background).sum(axis=2) > 60
    arm_b = np.abs(b - background).sum(axis=2) > 60
    overlap = (arm_a & arm_b).sum() / max(1, arm_b.sum())
    assert arm_b.sum() > 50 and overlap > 0.5


def test_the_cameras_of_one_size_share_one_render_context(monkeypatch) -> None:
    """A second camera costs no GL or render context of its own, and draws what its own renderer draws."""
    from arm4dof.envs.render import gl_backend, offscreen

    model, made = load_model(), []
    new_context = offscreen.new_context  # the renderer's: the name offscreen reads at each renderer made
    monkeypatch.setattr(offscreen, "new_context", lambda *a: made.append(a) or new_context(*a))
    data = _posed(model)
    with RendererPool() as pool:
        reach = pool.get(model, width=64, height=48, camera="reach", shadows=False)
        gl_backend.select_backend()  # the backend's probe context is made by now, not counted below
        made.clear()
        top = pool.get(model, width=64, height=48, camera="top", shadows=False)
        assert made == [] and top is not reach and top._con is reach._con
        assert pool.get(model, width=64, height=48, camera="top", shadows=False) is top
        alone = OffscreenRenderer(model, width=64, height=48, camera="top", shadows=False)
        try:
            np.testing.assert_array_equal(top.render(data), alone.render(data))  # the view's own camera
            np.testing.assert_array_equal(reach.render(data), pool.get(load_model(), width=64, height=48,
                                                                       camera="reach", shadows=False).render(data))
        finally:
            alone.close()
        assert not np.array_equal(top.render(data), reach.render(data))
        top.close()  # a view's close leaves the context to its renderer
        assert not top.closed and not reach.closed
        reach.render(data)
    assert reach.closed and top.closed
    with pytest.raises(RuntimeError):
        top.render(data)
