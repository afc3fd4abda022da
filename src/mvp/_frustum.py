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
        # the render worker's process imports this module before its GL backend is set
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
        near, far = model.vis.map.znear * extent, model.vis.map.zfar * extent
        tan_y = math.tan(math.radians(model.cam_fovy[self.cam]) / 2)
        tan_x = tan_y * width / height  # mjr_render: the viewport's aspect
        ox, oy = 1.0 / math.sqrt(1.0 + tan_x**2), 1.0 / math.sqrt(1.0 + tan_y**2)
        # The frustum's six planes in the camera's frame (x right, y up, looking along -z), unit
        # outward normals n and offsets c: a point v is outside a plane where n.v + c > 0
        # (public: the batched renderer culls every env's items against the same planes).
        self.normals = np.array(
            [
                [0.0, 0.0, 1.0],  # near: z = -near
                [0.0, 0.0, -1.0],  # far: z = -far
                [ox, 0.0, tan_x * ox],  # right: x = tan_x * depth
                [-ox, 0.0, tan_x * ox],  # left
                [0.0, oy, tan_y * oy],  # top
                [0.0, -oy, tan_y * oy],  # bottom
            ]
        )
        self.offsets = np.array([near, -far, 0.0, 0.0, 0.0, 0.0])
        self.groups = model.geom_group.copy()  # each geom's own group
        unbounded = np.isin(
            model.geom_type, (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD)
        )
        # Geoms never hidden: unbounded ones, and those no frame draws anyway (groups 3-5).
        never = unbounded | (model.geom_rbound <= 0) | (self.groups >= 3)
        radius = model.geom_rbound * _MARGIN + 1e-4
        self._radius = np.where(never, np.inf, radius)[:, None]  # (ngeom, 1)
        self.visible = np.ones(model.ngeom, bool)

    def in_view(self, data: Any) -> np.ndarray:
        """(ngeom,) bool: the geoms whose bounding sphere reaches into the camera's view, and
        those culling leaves alone (unbounded ones, those in groups that are not drawn)."""
        rot = data.cam_xmat[self.cam].reshape(3, 3)  # columns: the camera's axes in the world
        normals = self.normals @ rot.T  # the planes' normals in the world
        offsets = self.offsets - normals @ data.cam_xpos[self.cam]
        distance = data.geom_xpos @ normals.T + offsets  # (ngeom, 6): > 0 outside a plane
        return (distance <= self._radius).all(axis=1)

    def cull(self, data: Any) -> np.ndarray:
        """Hide the geoms outside the view of `data`'s camera pose (their poses: `mj_kinematics`
        or a later stage has run), show the others; returns the in-view mask."""
        if not self.enabled:
            return self.visible
        visible = self.in_view(data)
        if not np.array_equal(visible, self.visible):
            self.model.geom_group[:] = np.where(visible, self.groups, HIDDEN_GROUP)
            self.visible = visible
        return visible
