"""Pick: grasp a blue box on the table and lift it to a height of 0.8 m. Episode length 500 steps.

The object is a free body (a box of side 0.045 m for the Franka, 0.06 m for the Kuka, density
1000) reset at x = 0.5 + U(-0.1, 0.1), y = U(-0.2, 0.2), resting on the table, upright, at rest.
The episode ends early (terminated) when the object falls more than 0.04 m (Franka) / 0.06 m
(Kuka) below its start height, e.g. pushed off the table.

Generalisation variants (paper section 6.2) are options, not copies:

    Pick(FRANKA, object="sphere")                # "box" (default), "sphere", "cylinder"
    Pick(FRANKA, object="meshes/mug.obj", mesh_scale=0.001)   # any .obj / .stl file
    Pick(FRANKA, distractor="colour")            # None, "colour", "shape", "size"
    make_task("FrankaPick", distractor="shape")

A sphere has the box side as its diameter; a cylinder stands upright with the box side as its
diameter and height. A mesh is used as the file gives it (times `mesh_scale`), its file origin
being the body frame; it collides through its convex hull, its inertia is that of the hull, and
its resting height is found from its lowest vertex. Distractors are free bodies placed on the
table at least 0.15 m (in x-y) from the object: a green box of the object's side ("colour"), a
blue sphere of that diameter ("shape"), or a blue box 4/3 as large ("size": 0.06 m for the
Franka, as in the paper; 0.08 m for the Kuka, whose object is already 0.06 m).

MuJoCo adaptation, contacts: the object has `condim 4` (sliding and torsional friction, so a
two-finger grasp does not let it spin about the finger axis), friction (1.0, 0.01, 0.0001),
`solref (0.01, 1)` and `solimp (0.95, 0.99, 0.001, 0.5, 2)` (stiffer than MuJoCo's default, so
the fingers sink less into it); MuJoCo takes the larger friction of the two geoms of a contact.
The scene uses elliptic friction cones with impratio 10 (`use_grasp_friction`). Measured with
the scripted Franka grasp (`mvp.envs.scripted`, 8 seeds): lifted at 0.24 m/s to 0.8 m and held
300 steps, every box stayed in the hand (3-7 mm of slip); with condim 3 one of 8 fell, with
pyramidal cones all 8 (docs/tasks.md).

The object point of the reward and the features is the object's centre of mass.

Option `held_reward`, the held gate: the spec's `lift_bonus`, `goal_distance` and `goal_bonus`
paid wherever the object was, in the hand or in flight, and in version 0 oracle-state PPO on
KukaPick learned to bat the box into the air instead of grasping it (docs/notes/oracle-v0.md).
With the gate, those three terms pay only while a finger point is within HELD_DIST of the
object's centre, the hand condition of the `held` criterion. Version 1 gates the Kuka's terms;
the Franka's stay ungated (its parallel gripper cannot bat; FrankaPick 0.936 in version 0).
`held_reward=True` / `False` sets the gate whatever the robot and version; the default, None,
is the version's rule. Success stays the spec's; `held` tells a grasp from a throw.
"""

from __future__ import annotations

import os
import pathlib
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from mvp.envs.robots import Robot
from mvp.envs.scene import TABLE_TOP, add_task_sensor
from mvp.envs.tasks.base import (
    Readings,
    RobotSetup,
    Task,
    TrainingPreset,
    check_flag,
    inverse_distance,
)
from mvp.envs.tasks.fingers import (
    finger_distances,
    finger_feature_dim,
    finger_features,
    finger_raw_terms,
    finger_weights,
    use_grasp_friction,
)

OBJECT_DENSITY = 1000.0
OBJECT_RGBA = (0.0, 0.447, 0.741, 1.0)
OBJECT_X = 0.5
OBJECT_RANGE = (0.1, 0.2)
"""Object reset: x = OBJECT_X + U(-0.1, 0.1), y = U(-0.2, 0.2)."""
PRIMITIVES = ("box", "sphere", "cylinder")
MESH_SUFFIXES = (".obj", ".stl")
DISTRACTORS = ("colour", "shape", "size")
DISTRACTOR_RGBA = {"colour": (0.466, 0.674, 0.188, 1.0), "shape": OBJECT_RGBA, "size": OBJECT_RGBA}
DISTRACTOR_SIZE = 4.0 / 3.0
"""The "size" distractor's side relative to the object side."""
DISTRACTOR_MIN_DIST = 0.15
DISTRACTOR_RANGE = (0.15, 0.35)
"""Distractor reset: x = OBJECT_X + U(-0.15, 0.15), y = U(-0.35, 0.35), at least
DISTRACTOR_MIN_DIST from the object in x-y (rejection sampling)."""

# Object contacts (see the module docstring).
OBJECT_CONDIM = 4
OBJECT_FRICTION = (1.0, 0.01, 0.0001)
OBJECT_SOLREF = (0.01, 1.0)
OBJECT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)

GOAL_HEIGHT = 0.8
FINGER_EPS = 0.04
"""Finger terms: weight / (FINGER_EPS + max(d, finger_dmin)), finger_dmin per robot."""
GOAL_DIST_EPS = 0.04


@dataclass(frozen=True)
class PickWeights:
    """Pick's (and Move's) reward weights for one robot (docs/tasks.md, Pick): reward = sum of
    weight x raw term."""

    fingers: dict[str, float]
    """finger point -> weight of its pull toward the object (x 1 / (0.04 + max(d, d_min)))."""
    lift_bonus: float = 2.0
    """x 1 while the object is lifted (the spec's 4.0 x 0.5)."""
    goal_distance: float = 1.28
    """x 1 / (0.04 + og_d) while lifted: the pull of the object to the goal."""
    goal_bonus: float = 2.0
    """x 1 within the goal-bonus distance (the spec's 4.0 x 0.5)."""

    def terms(self) -> dict[str, float]:
        return finger_weights(self.fingers) | {
            "lift_bonus": self.lift_bonus,
            "goal_distance": self.goal_distance,
            "goal_bonus": self.goal_bonus,
        }


@dataclass(frozen=True)
class PickRobot(RobotSetup):
    """Pick's (and Move's) setup for one robot."""

    object_side: float = 0.05
    """The object's side (box), diameter (sphere, cylinder) or mesh scale reference, in metres."""
    above: float = 0.02
    """The object counts as lifted when its height exceeds the start height by this much."""
    drop: float = 0.05
    """Terminated when the object is this far below its start height."""
    finger_dmin: float = 0.02
    """Finger terms: weight / (FINGER_EPS + max(d, finger_dmin))."""
    goal_bonus_dist: float = 0.04
    """The goal bonus within this distance of the goal."""
    success_dist: float = 0.1
    """Success: og_d <= success_dist (Pick: the object at least 0.7 m high)."""


ROBOTS = {
    "franka": PickRobot(
        preset=TrainingPreset(2000, 1e-3),
        weights=PickWeights({"lf": 0.08, "rf": 0.08}),
        object_side=0.045,
        above=0.015,
        drop=0.04,
        finger_dmin=0.02,
        goal_bonus_dist=0.04,
        success_dist=0.1,
    ),
    "kuka": PickRobot(
        preset=TrainingPreset(2000, 5e-4),
        # The thumb counts double: it opposes the three fingers.
        weights=PickWeights({"index": 0.04, "middle": 0.04, "ring": 0.04, "thumb": 0.08}),
        object_side=0.06,
        above=0.02,
        drop=0.06,
        finger_dmin=0.03,
        goal_bonus_dist=0.06,
        success_dist=0.1,
    ),
}
HELD_DIST = 0.08
"""Criterion `held`: the success condition with a finger point within this distance of the
object's centre (a grasp holds it at 2-5 cm)."""


def _check_choice(name: str, value: object, choices: tuple) -> None:
    if value not in choices:
        raise ValueError(f"unknown {name} {value!r}; choose one of {', '.join(map(repr, choices))}")


class Pick(Task):
    """Lift the object to GOAL_HEIGHT. Options: `object`, `distractor`, `mesh_scale`,
    `held_reward`."""

    episode_length = 500
    state_arrays = ("object_start",)
    robots = ROBOTS
    test_time_options = ("object", "distractor", "mesh_scale")
    variants = {
        "none": (),
        "colour": ("distractor=colour",),
        "shape": ("distractor=shape",),
        "size": ("distractor=size",),
        "sphere": ("object=sphere",),
        "cylinder": ("object=cylinder",),
    }
    """The paper's distractors (a green box, a blue sphere, a larger blue box) and the other
    primitive objects."""
    criteria_names = ("held",)
    """`held`: success with the object in the hand (a finger point within HELD_DIST of it), for
    10 steps like success. The spec's success asks only where the object is, so an object batted
    into the air that passes the goal region slowly enough meets it; oracle-state PPO on KukaPick
    learns to do that early in training (docs/results.md). `held` tells the two apart."""
    goal_feature_dim = 1  # the height to go: Franka 16, Kuka 31

    def __init__(
        self,
        robot: Robot,
        object: str = "box",
        distractor: str | None = None,
        mesh_scale: float = 1.0,
        held_reward: bool | None = None,
        **rules: Any,
    ):
        super().__init__(robot, **rules)
        self.name = f"{robot.name.title()}{type(self).__name__}"
        self.side = self.robots[robot.name].object_side
        if isinstance(object, str | os.PathLike) and str(object).lower().endswith(MESH_SUFFIXES):
            path = pathlib.Path(object).expanduser().resolve()
            if not path.is_file():
                raise FileNotFoundError(f"object mesh file not found: {path}")
            self.object: str = str(path)
        else:
            _check_choice("object", object, PRIMITIVES + tuple(f"*{s}" for s in MESH_SUFFIXES))
            self.object = object
        if distractor is not None:
            _check_choice("distractor", distractor, (None, *DISTRACTORS))
        if not mesh_scale > 0:
            raise ValueError(f"mesh_scale must be positive, got {mesh_scale}")
        check_flag("held_reward", held_reward)
        if held_reward is None:  # the version's rule: the Kuka's terms gated from v1
            held_reward = robot.name == "kuka" and self.version >= 1
        self.distractor = distractor
        self.mesh_scale = float(mesh_scale)
        self.held_reward = bool(held_reward)
        """Whether the lift and goal terms pay only with the object in the hand."""
        self.feature_dim = finger_feature_dim(robot) + self.goal_feature_dim

    # -- scene ---------------------------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec) -> None:
        use_grasp_friction(spec)
        self._add_object(spec, "object", self.object, self.side, OBJECT_RGBA)
        if self.distractor is not None:
            shape = "sphere" if self.distractor == "shape" else "box"
            side = self.side * (DISTRACTOR_SIZE if self.distractor == "size" else 1.0)
            self._add_object(spec, "distractor", shape, side, DISTRACTOR_RGBA[self.distractor])
        add_task_sensor(
            spec, "object", mujoco.mjtSensor.mjSENS_SUBTREECOM, mujoco.mjtObj.mjOBJ_BODY, "object"
        )

    def _add_object(
        self,
        spec: mujoco.MjSpec,
        name: str,
        shape: str,
        side: float,
        rgba: tuple[float, ...],
    ) -> None:
        body = spec.worldbody.add_body(name=name)
        body.add_freejoint(name=name)
        geom = body.add_geom(
            name=name,
            density=OBJECT_DENSITY,
            rgba=list(rgba),
            condim=OBJECT_CONDIM,
            friction=list(OBJECT_FRICTION),
            solref=list(OBJECT_SOLREF),
            solimp=list(OBJECT_SOLIMP),
        )
        if shape == "box":
            geom.type, geom.size = mujoco.mjtGeom.mjGEOM_BOX, [side / 2] * 3
        elif shape == "sphere":
            geom.type, geom.size = mujoco.mjtGeom.mjGEOM_SPHERE, [side / 2, 0, 0]
        elif shape == "cylinder":
            geom.type, geom.size = mujoco.mjtGeom.mjGEOM_CYLINDER, [side / 2, side / 2, 0]
        else:
            mesh = spec.add_mesh(name=f"{name}_mesh", file=shape, scale=[self.mesh_scale] * 3)
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
            geom.type, geom.meshname = mujoco.mjtGeom.mjGEOM_MESH, mesh.name

    def bind(self, model: mujoco.MjModel, num_envs: int) -> None:
        super().bind(model, num_envs)
        self._model = model
        self._bodies = ["object"] + (["distractor"] if self.distractor else [])
        self._qpos_adr, self._dof_adr, self._rest_z = {}, {}, {}
        for name in self._bodies:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            self._qpos_adr[name] = int(model.jnt_qposadr[jid])
            self._dof_adr[name] = int(model.jnt_dofadr[jid])
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            self._rest_z[name] = TABLE_TOP - _lowest_point(model, bid)
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
        self.com_offset = model.body_ipos[bid].copy()
        """The object's centre of mass in its body frame."""
        self.start_height = self._rest_z["object"] + float(self.com_offset[2])
        """Height of the object's centre of mass resting on the table."""
        self.object_start = np.zeros((num_envs, 3))

    # -- episode -------------------------------------------------------------------------------
    def reset(
        self, env_ids: np.ndarray, rng: np.random.Generator, datas: list[mujoco.MjData]
    ) -> None:
        n = len(env_ids)
        xy = np.stack(
            [
                OBJECT_X + rng.uniform(-1, 1, n) * OBJECT_RANGE[0],
                rng.uniform(-1, 1, n) * OBJECT_RANGE[1],
            ],
            axis=-1,
        )
        self.set_object_pose(env_ids, np.c_[xy, np.full(n, self._rest_z["object"])], datas)
        if self.distractor is not None:
            # 64 candidates per env: the free area is most of the range, so one always fits.
            cand = rng.uniform(-1, 1, (n, 64, 2)) * DISTRACTOR_RANGE + (OBJECT_X, 0.0)
            ok = np.linalg.norm(cand - xy[:, None], axis=-1) >= DISTRACTOR_MIN_DIST
            pick = cand[np.arange(n), np.argmax(ok, axis=1)]
            z = np.full(n, self._rest_z["distractor"])
            self._set_body_pose("distractor", env_ids, np.c_[pick, z], datas)

    def set_object_pose(
        self, env_ids: np.ndarray, pos: np.ndarray, datas: list[mujoco.MjData]
    ) -> None:
        """Place the object body of `env_ids` at `pos` (N, 3), upright and at rest."""
        self._set_body_pose("object", env_ids, pos, datas)
        self.object_start[env_ids] = pos

    def _set_body_pose(
        self, name: str, env_ids: np.ndarray, pos: np.ndarray, datas: list[mujoco.MjData]
    ) -> None:
        qa, va = self._qpos_adr[name], self._dof_adr[name]
        for k, i in enumerate(env_ids):
            datas[i].qpos[qa : qa + 7] = (*pos[k], 1.0, 0.0, 0.0, 0.0)
            datas[i].qvel[va : va + 6] = 0.0

    # -- per step ------------------------------------------------------------------------------
    @staticmethod
    def object_pos(r: Readings) -> np.ndarray:
        return r.extra["object"]  # (N, 3) centre of mass

    def goal_distance(self, r: Readings) -> np.ndarray:
        """(N,) og_d: Pick |GOAL_HEIGHT - z|."""
        return np.abs(GOAL_HEIGHT - self.object_pos(r)[:, 2])

    def to_goal_features(self, r: Readings) -> np.ndarray:
        """(N, goal_feature_dim) features after the finger features: Pick the height to go."""
        return (GOAL_HEIGHT - self.object_pos(r)[:, 2])[:, None]

    def lifted(self, r: Readings) -> np.ndarray:
        return self.object_pos(r)[:, 2] - self.start_height > self.setup.above

    def features(self, r: Readings) -> np.ndarray:
        obj = self.object_pos(r)
        return np.concatenate(
            [finger_features(self.robot, r, obj), self.to_goal_features(r)], axis=-1
        )

    def raw_terms(self, r: Readings) -> dict[str, np.ndarray]:
        dist = finger_distances(self.robot, r, self.object_pos(r))
        terms = finger_raw_terms(dist, FINGER_EPS, self.setup.finger_dmin)
        above = self.lifted(r)
        og_d = self.goal_distance(r)
        bonus = og_d <= self.setup.goal_bonus_dist
        if self.held_reward:
            hand = _nearest(dist) <= HELD_DIST
            above, bonus = above & hand, bonus & hand
        terms["lift_bonus"] = above.astype(np.float64)
        terms["goal_distance"] = inverse_distance(og_d, GOAL_DIST_EPS) * above
        terms["goal_bonus"] = bonus.astype(np.float64)
        return terms

    def success(self, r: Readings) -> np.ndarray:
        return self.goal_distance(r) <= self.setup.success_dist

    def nearest_finger(self, r: Readings) -> np.ndarray:
        """(N,) distance from the object's centre to the nearest finger point."""
        return _nearest(finger_distances(self.robot, r, self.object_pos(r)))

    def points_of_interest(self, r: Readings) -> dict[str, np.ndarray]:
        return {"object": self.object_pos(r).copy()}

    def criteria(self, r: Readings) -> dict[str, np.ndarray]:
        dist = finger_distances(self.robot, r, self.object_pos(r))
        return {"held": self.success(r) & (_nearest(dist) <= HELD_DIST)}

    def terminated(self, r: Readings) -> np.ndarray:
        return self.object_pos(r)[:, 2] < self.start_height - self.setup.drop


def _nearest(dist: dict[str, np.ndarray]) -> np.ndarray:
    return np.min(list(dist.values()), axis=0)


def in_hand(robot: Robot, r: Readings, point: np.ndarray) -> np.ndarray:
    """(N,) the hand condition of `held`, `held_reward` and Move's `carry`: a finger point
    within HELD_DIST of `point`."""
    return _nearest(finger_distances(robot, r, point)) <= HELD_DIST


def _lowest_point(model: mujoco.MjModel, body: int) -> float:
    """Lowest z of the body's collision geoms in the body frame (body upright)."""
    low = np.inf
    for g in np.flatnonzero(model.geom_bodyid == body):
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        rot, pos, size = rot.reshape(3, 3), model.geom_pos[g], model.geom_size[g]
        kind = mujoco.mjtGeom(int(model.geom_type[g]))
        if kind == mujoco.mjtGeom.mjGEOM_MESH:
            m = model.geom_dataid[g]
            adr, num = model.mesh_vertadr[m], model.mesh_vertnum[m]
            z = (model.mesh_vert[adr : adr + num] @ rot.T)[:, 2].min()
        elif kind == mujoco.mjtGeom.mjGEOM_BOX:
            z = -np.abs(rot[2]) @ size
        elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            z = -size[0]
        elif kind in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
            az = abs(rot[2, 2])
            radial = size[0] * (
                1.0 if kind == mujoco.mjtGeom.mjGEOM_CAPSULE else np.sqrt(1 - az**2)
            )
            z = -size[1] * az - radial
        else:
            raise ValueError(f"geom type {kind} not supported for a pick object")
        low = min(low, pos[2] + z)
    return float(low)
