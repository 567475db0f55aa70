"""The grid a render context draws each plane with.

MuJoCo draws a plane as a grid of quads whose spacing is the plane's third size [m], and fixes that
grid when the render context (``MjrContext``) is made. The grid only matters where lighting varies
across a quad: under spot and point lights, which MuJoCo's fixed-function lighting evaluates at the
quads' corners. Under directional lights only (the headlight is one) a fine grid draws the same picture
with more triangles, and software OpenGL pays for each: the shipped arm's 12 m floor at 0.1 m is
14 400 quads, about 40% of a 320x240 frame. :func:`plane_spacing_m` gives the spacing a render context
is made with; :class:`~arm4dof.envs.render.offscreen.OffscreenRenderer` uses it and leaves the model as
it was (its sizes, and so its hash, are untouched).
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = ["PLANE_QUADS_PER_SIDE", "plane_spacing_m"]

#: Most quads along a finite plane's longer side that a context made under directional light draws it with
#: (fewer where the model's own spacing is coarser already).
PLANE_QUADS_PER_SIDE = 12


def plane_spacing_m(model: mujoco.MjModel) -> NDArray:
    """Each geom's third size as a render context should see it [m], ``(ngeom,)``: a finite plane's spacing
    raised to its longer side over :data:`PLANE_QUADS_PER_SIDE` when every light of ``model`` is directional;
    every other value (other geoms, infinite planes, any plane when a spot, point or image light exists) as
    in the model."""
    spacing = model.geom_size[:, 2].copy()
    if np.any(model.light_type != mujoco.mjtLightType.mjLIGHT_DIRECTIONAL):
        return spacing
    side_m = 2.0 * model.geom_size[:, :2].max(axis=1)
    finite = (model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE) & (model.geom_size[:, :2].min(axis=1) > 0)
    spacing[finite] = np.maximum(spacing[finite], side_m[finite] / PLANE_QUADS_PER_SIDE)
    return spacing
