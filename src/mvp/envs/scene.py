"""Scene building shared by every task: floor, lights, table, robot, cameras, points and sensors.

Everything a task reads each step goes through MuJoCo sensors, so that one copy of
`MjData.sensordata` per env brings back joint positions and velocities, the named points and the
arm contact forces together.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from mvp.envs.assets import decimate_visual_meshes
from mvp.envs.robots import Robot

TABLE_SIZE = (0.6, 1.0, 0.4)
"""Table box extent (x, y, z); its top is at z = 0.4 and spans x in [0.2, 0.8]."""
TABLE_CENTER = (0.5, 0.0, 0.2)
TABLE_TOP = TABLE_CENTER[2] + TABLE_SIZE[2] / 2

VISUAL_MODES = ("fast", "full")
"""`fast`: decimated visual meshes (5 % of the faces) and no shadows, for CPU rendering speed.
`full`: the original Menagerie meshes with shadows, for figures."""

FAST_FACE_FRACTION = 0.05
HIDDEN_GROUP = 5
"""Geom/site group never rendered: points, touch volumes."""


@dataclass(frozen=True)
class SensorLayout:
    """Where each reading lives in `sensordata`, compiled once per scene."""

    q: np.ndarray
    """(dof,) sensordata indices of the joint positions."""
    qd: np.ndarray
    points: dict[str, np.ndarray]
    """point name -> (3,) indices of its world position."""
    touch: np.ndarray
    """(n_arm_bodies,) indices of the arm contact normal forces."""
    extra: dict[str, np.ndarray]
    """task sensor name -> indices."""

    @classmethod
    def from_model(cls, model: mujoco.MjModel, robot: Robot) -> SensorLayout:
        def idx(name: str) -> np.ndarray:
            sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
            if sid < 0:
                raise KeyError(f"scene has no sensor '{name}'")
            adr, dim = model.sensor_adr[sid], model.sensor_dim[sid]
            return np.arange(adr, adr + dim)

        names = [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i) for i in range(model.nsensor)
        ]
        return cls(
            q=np.concatenate([idx(f"q:{j}") for j in robot.joints]),
            qd=np.concatenate([idx(f"qd:{j}") for j in robot.joints]),
            points={p: idx(f"p:{p}") for p in robot.points},
            touch=np.concatenate([idx(f"touch:{b}") for b in robot.arm_bodies]),
            extra={n[2:]: idx(n) for n in names if n.startswith("x:")},
        )


def _add_robot_sensors(spec: mujoco.MjSpec, robot: Robot) -> None:
    for j in robot.joints:
        spec.add_sensor(
            name=f"q:{j}",
            type=mujoco.mjtSensor.mjSENS_JOINTPOS,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            objname=j,
        )
        spec.add_sensor(
            name=f"qd:{j}",
            type=mujoco.mjtSensor.mjSENS_JOINTVEL,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            objname=j,
        )
    for name, point in robot.points.items():
        spec.body(point.body).add_site(
            name=f"point:{name}", pos=list(point.offset), size=[0.005] * 3, group=HIDDEN_GROUP
        )
        spec.add_sensor(
            name=f"p:{name}",
            type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=f"point:{name}",
        )
    for b in robot.arm_bodies:
        # A touch sensor sums the normal forces of the body's contacts inside its site; a sphere
        # larger than any link makes that every contact of the link.
        spec.body(b).add_site(
            name=f"touch:{b}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[0.5, 0, 0],
            group=HIDDEN_GROUP,
        )
        spec.add_sensor(
            name=f"touch:{b}",
            type=mujoco.mjtSensor.mjSENS_TOUCH,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=f"touch:{b}",
        )


def add_task_sensor(
    spec: mujoco.MjSpec, name: str, type: mujoco.mjtSensor, objtype: mujoco.mjtObj, objname: str
) -> None:
    """A task reading, available as `readings.extra[name]` each step."""
    spec.add_sensor(name=f"x:{name}", type=type, objtype=objtype, objname=objname)


def add_marker(spec: mujoco.MjSpec, name: str, radius: float, rgba: tuple[float, ...]) -> None:
    """A visual-only sphere on a mocap body (its position lives in MjData: one per env)."""
    body = spec.worldbody.add_body(name=name, mocap=True)
    body.add_geom(
        name=f"{name}_geom",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[radius, 0, 0],
        rgba=list(rgba),
        contype=0,
        conaffinity=0,
        group=0,
    )


def build_scene(robot: Robot, visual: str = "fast", table: bool = True) -> mujoco.MjSpec:
    """The shared scene for `robot`: tasks add their objects to the returned spec, then compile."""
    if visual not in VISUAL_MODES:
        raise ValueError(f"unknown visual mode '{visual}'; choose one of {', '.join(VISUAL_MODES)}")
    spec = robot.build_spec()
    if visual == "fast":
        decimate_visual_meshes(spec, FAST_FACE_FRACTION)
    for light in list(spec.lights):
        spec.delete(light)
    spec.option.timestep = 1.0 / 240.0
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    spec.visual.quality.shadowsize = 4096 if visual == "full" else 0
    # Multisampling more than halves software-rendering speed; fast mode renders without it.
    spec.visual.quality.offsamples = 4 if visual == "full" else 0
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]

    base = spec.body(robot.base_body)
    base.pos = list(robot.base_pos)
    base.quat = [np.cos(robot.base_yaw / 2), 0.0, 0.0, np.sin(robot.base_yaw / 2)]

    world = spec.worldbody
    floor_tex = spec.add_texture(
        name="floor",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=256,
        height=256,
        rgb1=[0.32, 0.34, 0.36],
        rgb2=[0.28, 0.30, 0.32],
    )
    spec.add_material(
        name="floor", textures=["", floor_tex.name], texrepeat=[6, 6], reflectance=0.0
    )
    world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.05], material="floor"
    )
    world.add_light(
        name="key",
        pos=[0.6, -0.4, 2.5],
        dir=[-0.1, 0.15, -1.0],
        diffuse=[0.6, 0.6, 0.6],
        castshadow=visual == "full",
        cutoff=70,
    )
    if table:
        world.add_geom(
            name="table",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[s / 2 for s in TABLE_SIZE],
            pos=list(TABLE_CENTER),
            rgba=[0.62, 0.52, 0.42, 1.0],
            friction=[1.0, 0.005, 0.0001],
        )
    world.add_camera(
        name="third", pos=[-0.35, -1.1, 1.35], xyaxes=[0.84, -0.54, 0, 0.27, 0.42, 0.87], fovy=50
    )

    cam = robot.wrist_camera
    spec.body(cam.body).add_camera(
        name="wrist", pos=list(cam.pos), xyaxes=list(cam.xyaxes), fovy=cam.fovy
    )
    _add_robot_sensors(spec, robot)
    return spec
