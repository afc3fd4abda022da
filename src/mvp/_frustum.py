"""Frustum culling of a camera's frames: before MuJoCo builds a frame's scene, hide the geoms
whose bounding sphere lies wholly outside the camera's view, so that they are never drawn.

The wrist camera of a PixMC scene sees a few of the geoms MuJoCo draws for it (FrankaReach: 8 of
61, 449 of their 8,243 faces; docs/benchmarks.md), and MuJoCo's renderer culls nothing itself:
every geom of the visible groups is drawn every frame. A geom outside the view frustum makes no
pixel (the scenes draw no shadows or reflections in the `fast` visual mode, and light does not
depend on geoms), so hiding it leaves every pixel of the frame as it was; the test
`tests/envs/test_render.py` checks that frames are bit-identical on every task.

How: each geom's bounding sphere (centre `geom_xpos`, radius `geom_rbound`, a little enlarged)
is tested against the frustum's six planes (the camera's near and far clip distances and its
field of view, as mjv_updateScene and mjr_render compute them); a geom outside is moved into
geom group 5, which MuJoCo's default scene option does not draw, and back to its own group when
it is in view again. That changes the model's `geom_group`: use a model of one's own per
renderer (each render process has one). Geoms without a finite bound (planes, height fields)
are always drawn.

This module imports numpy and mujoco only: the render worker processes (mvp._render_worker)
use it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

HIDDEN_GROUP = 5
"""The geom group culled geoms are moved to: not drawn by MuJoCo's default `mjvOption`
(groups 0-2 drawn, 3-5 not)."""

_MARGIN = 1.01
"""Bounding spheres are enlarged by 1 % (and 0.1 mm): the frame is rasterised in float32."""


class FrustumCuller:
    """Hides, per frame, the geoms of `model` outside the view of its fixed camera `camera`
    rendered at `height` x `width` pixels (`cull(data)` before `update_scene`)."""

    def __init__(self, model: Any, camera: str, height: int, width: int):
        import mujoco

        self.model = model
        self.cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self.cam < 0:
            raise ValueError(f"no camera named {camera!r} in the model")
        # Where geoms out of view can still change pixels (shadows cast into view, reflections)
        # or the frustum is not the one computed here (intrinsics, orthographic), draw all.
        shadows = model.vis.quality.shadowsize > 0 and bool(np.any(model.light_castshadow))
        reflections = model.nmat > 0 and bool(np.any(model.mat_reflectance > 0))
        self.enabled = not (
            shadows
            or reflections
            or np.any(model.cam_sensorsize[self.cam])
            or model.cam_projection[self.cam] != mujoco.mjtProjection.mjPROJ_PERSPECTIVE
        )
        extent = model.stat.extent
        self.near = model.vis.map.znear * extent
        self.far = model.vis.map.zfar * extent
        self.tan_y = math.tan(math.radians(model.cam_fovy[self.cam]) / 2)
        self.tan_x = self.tan_y * width / height  # mjr_render: the viewport's aspect
        self.groups = model.geom_group.copy()  # each geom's own group
        unbounded = np.isin(
            model.geom_type, (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD)
        )
        self.always = unbounded | (model.geom_rbound <= 0)
        self.radius = model.geom_rbound * _MARGIN + 1e-4
        self.drawn = self.groups < HIDDEN_GROUP  # the geoms culling may hide
        self.visible = np.ones(model.ngeom, bool)

    def in_view(self, data: Any) -> np.ndarray:
        """(ngeom,) bool: the geoms whose bounding sphere reaches into the camera's view."""
        rot = data.cam_xmat[self.cam].reshape(3, 3)  # columns: the camera's x, y, z in world
        v = (data.geom_xpos - data.cam_xpos[self.cam]) @ rot  # camera frame (x right, y up)
        x, y, depth = v[:, 0], v[:, 1], -v[:, 2]  # it looks along its -z
        r = self.radius
        ox = 1.0 / math.sqrt(1.0 + self.tan_x**2)  # side planes' unit normals
        oy = 1.0 / math.sqrt(1.0 + self.tan_y**2)
        inside = (depth > self.near - r) & (depth < self.far + r)
        inside &= (np.abs(x) - self.tan_x * depth) * ox <= r
        inside &= (np.abs(y) - self.tan_y * depth) * oy <= r
        return inside | self.always

    def cull(self, data: Any) -> np.ndarray:
        """Hide the geoms outside the view of `data`'s camera pose (their poses: `mj_kinematics`
        or a later stage has run), show the others; returns the in-view mask."""
        if not self.enabled:
            return self.visible
        visible = self.in_view(data)
        if not np.array_equal(visible, self.visible):
            self.model.geom_group[:] = np.where(visible | ~self.drawn, self.groups, HIDDEN_GROUP)
            self.visible = visible
        return visible
