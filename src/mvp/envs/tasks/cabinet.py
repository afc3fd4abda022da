"""Cabinet: grasp the handle of a cabinet's top drawer and pull the drawer open. No table;
episode length 500 steps.

The cabinet is built here with MjSpec (the original used the Sektion cabinet of IsaacGymEnvs):
a carcass of 2 cm panels, 0.4 m deep, 0.6 m wide and 0.9 m tall; a top drawer on a slide joint
along +x (toward the robot), range [0, 0.4] m, damping 10 N s/m; a horizontal handle bar (a box
2 cm deep, 20 cm wide, 4 cm tall, on two standoffs 5 cm in front of the drawer front) that the
fingers can close around; 4 prop boxes of 8 cm, density 400, in the drawer on a 2 x 2 grid
(+-4.5 cm). With the cabinet root at (0.05, 0, 0.45) the handle centre, the point h of the
reward, is at (0.41, 0, 0.78).

MuJoCo adaptation: the cabinet root is a mocap body, placed per env at reset (the model is
shared by all envs), so the carcass is static; the drawer is its child (their contacts are
filtered as parent-child contacts) and the props are free bodies placed relative to the root at
reset. The Menagerie Franka gripper squeezes weakly (100 N/m times its opening, about 2 N on this
handle), so the handle has flat faces, friction 2 and condim 4, elliptic friction cones are used
(`use_grasp_friction`) and the drawer is light (density 300, 1.8 kg); the gap behind the handle
lets fingers hook behind it. The Franka `around` condition is symmetric: the handle is between
the two finger points in height, whichever finger is on top.

Option `pull`: the Franka reward has a `pull` term for opening the drawer while holding the
handle (`3.0 * around * (1 - leaves) * 2 open`). Version 0's Kuka reward had none, and
oracle-state PPO on KukaCabinet learned to open the drawer without the grasp its success asks
for (docs/notes/oracle-v0.md); version 1 adds `3.0 * holds * 2 open` to the Kuka reward, holds =
the success's hand condition (index and thumb tips within HOLD_DIST of the handle). `pull=False`
drops the term, `pull=True` adds it whatever the version; the default, None, is the version's rule.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from mvp.envs.robots import Robot
from mvp.envs.scene import add_task_sensor
from mvp.envs.tasks.base import Readings, Task, check_flag
from mvp.envs.tasks.fingers import (
    finger_distances,
    finger_feature_dim,
    finger_features,
    finger_terms,
    use_grasp_friction,
)

ROOT_CENTER = (0.05, 0.0, 0.45)
ROOT_RANGE = (0.075, 0.075, 0.05)
"""Cabinet root reset: centre + U(-range, range) per axis."""
OPEN_MAX = 0.4
"""Drawer slide range [0, OPEN_MAX] metres along +x."""
DRAWER_DAMPING = 10.0
HANDLE_POS = (0.36, 0.0, 0.33)
"""Handle bar centre in the cabinet root frame."""
PROP_SIZE = 0.08
PROP_DENSITY = 400.0
PROP_SPACING = 0.045
PROP_CENTER = (0.11, 0.0, 0.3105)
"""Centre of the 2 x 2 prop grid in the root frame (resting on the drawer bottom, +0.5 mm)."""

# Reward weights (docs/tasks.md, Cabinet).
FINGER_WEIGHTS = {
    "franka": {"lf": 0.06, "rf": 0.06},  # pull each finger point toward the handle
    "kuka": {"index": 0.04, "middle": 0.04, "ring": 0.04, "thumb": 0.08},  # thumb counts double
}
FINGER_EPS = {"franka": 0.016, "kuka": 0.04}  # weight / (eps + max(d, FINGER_DMIN))
FINGER_DMIN = 0.008
AROUND_WEIGHT = 1.0  # Franka: 1.0 * 0.5 while the handle is between the fingers in height
OPENED_WEIGHT = 2.0  # 2.0 * 0.5 once the drawer is open more than OPENED
OPENED = 0.01
OPEN_WEIGHT = 6.0  # 6.0 * open: dense reward for every centimetre opened
PULL_WEIGHT = 3.0  # Franka: 3.0 * around * (1 - leaves) * 2 open: opening while holding the handle
# (Kuka with the `pull` option: 3.0 * holds * 2 open)
LEAVE_DIST = 0.04  # Franka: the fingers "leave" the handle when either is this far from it
GOAL_WEIGHT = 2.0  # 2.0 * 0.5 within GOAL_DIST of fully open
GOAL_DIST = 0.1

SUCCESS_OPEN = 0.32
"""Success: open >= SUCCESS_OPEN with the hand on the handle (Franka: neither finger leaves;
Kuka: index and thumb within HOLD_DIST)."""
HOLD_DIST = 0.04

HANDLE_HALF = (0.01, 0.1, 0.02)
"""Handle bar half extents: 2 cm deep, 20 cm wide, 4 cm tall; flat faces for the finger pads."""
HANDLE_FRICTION = (2.0, 0.01, 0.0001)
HANDLE_CONDIM = 4
DRAWER_DENSITY = 300.0
CARCASS_RGBA = (0.80, 0.76, 0.68, 1.0)
DRAWER_RGBA = (0.88, 0.85, 0.78, 1.0)
HANDLE_RGBA = (0.22, 0.22, 0.25, 1.0)
PROP_RGBA = (
    (0.85, 0.33, 0.10, 1),
    (0.93, 0.69, 0.13, 1),
    (0.49, 0.18, 0.56, 1),
    (0.30, 0.75, 0.93, 1),
)

# Carcass panels in the root frame: (centre, half extents). Outside: x in [-0.11, 0.29],
# y in [-0.3, 0.3], z in [-0.45, 0.45]; the drawer compartment is z in [0.25, 0.43].
_CARCASS = (
    ((0.09, 0.0, 0.44), (0.20, 0.30, 0.01)),  # top
    ((0.09, 0.0, -0.44), (0.20, 0.30, 0.01)),  # bottom
    ((0.09, 0.29, 0.0), (0.20, 0.01, 0.43)),  # side
    ((0.09, -0.29, 0.0), (0.20, 0.01, 0.43)),  # side
    ((-0.10, 0.0, 0.0), (0.01, 0.28, 0.43)),  # back
    ((0.09, 0.0, 0.24), (0.20, 0.28, 0.01)),  # shelf under the drawer
    ((0.28, 0.0, -0.095), (0.01, 0.28, 0.335)),  # closed front below the drawer
)
# Drawer panels in the root frame (drawer closed); the front face is at x = 0.31, 5 cm behind
# the handle centre.
_DRAWER = (
    ((0.30, 0.0, 0.34), (0.01, 0.29, 0.085)),  # front, in front of the carcass
    ((0.11, 0.0, 0.2625), (0.18, 0.265, 0.0075)),  # bottom
    ((0.11, 0.26, 0.32), (0.18, 0.005, 0.05)),  # side
    ((0.11, -0.26, 0.32), (0.18, 0.005, 0.05)),  # side
    ((-0.065, 0.0, 0.32), (0.005, 0.255, 0.05)),  # back
)
_STANDOFF_Y = 0.085


class Cabinet(Task):
    table = False
    episode_length = 500
    criteria_names = ("opened",)
    """`opened`: open >= SUCCESS_OPEN wherever the hand is, the original PixMC code's success
    (it dropped the hand condition), so that runs can be compared with the paper's curves."""

    def __init__(self, robot: Robot, pull: bool | None = None, **rules: Any):
        super().__init__(robot, **rules)
        self.name = f"{robot.name.title()}Cabinet"
        check_flag("pull", pull)
        if pull is None:  # the version's rule: the Franka always, the Kuka from v1
            pull = robot.name == "franka" or self.version >= 1
        self.pull = pull
        """Whether the reward has the `pull` term."""
        self.feature_dim = finger_feature_dim(robot) + 1  # + to_goal: Franka 16, Kuka 31

    # -- scene ---------------------------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec) -> None:
        use_grasp_friction(spec)
        box = mujoco.mjtGeom.mjGEOM_BOX
        root = spec.worldbody.add_body(name="cabinet", mocap=True, pos=list(ROOT_CENTER))
        for k, (pos, half) in enumerate(_CARCASS):
            root.add_geom(
                name=f"cabinet_{k}", type=box, pos=list(pos), size=list(half), rgba=CARCASS_RGBA
            )
        drawer = root.add_body(name="drawer")
        drawer.add_joint(
            name="drawer_slide",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[1, 0, 0],
            range=[0.0, OPEN_MAX],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=DRAWER_DAMPING,
        )
        for k, (pos, half) in enumerate(_DRAWER):
            drawer.add_geom(
                name=f"drawer_{k}",
                type=box,
                pos=list(pos),
                size=list(half),
                rgba=DRAWER_RGBA,
                density=DRAWER_DENSITY,
            )
        hx, _, hz = HANDLE_POS
        drawer.add_geom(
            name="handle",
            type=box,
            pos=list(HANDLE_POS),
            size=list(HANDLE_HALF),
            rgba=HANDLE_RGBA,
            friction=list(HANDLE_FRICTION),
            condim=HANDLE_CONDIM,
        )
        front = _DRAWER[0][0][0] + _DRAWER[0][1][0]
        for k, y in enumerate((-_STANDOFF_Y, _STANDOFF_Y)):
            drawer.add_geom(
                name=f"handle_standoff_{k}",
                type=box,
                pos=[(front + hx - HANDLE_HALF[0]) / 2, y, hz],
                size=[(hx - HANDLE_HALF[0] - front) / 2, 0.006, 0.006],
                rgba=HANDLE_RGBA,
            )
        drawer.add_site(name="handle", pos=list(HANDLE_POS), size=[0.005] * 3, group=5)
        for k in range(4):
            prop = spec.worldbody.add_body(name=f"prop{k}")
            prop.add_freejoint(name=f"prop{k}")
            prop.add_geom(
                name=f"prop{k}",
                type=box,
                size=[PROP_SIZE / 2] * 3,
                density=PROP_DENSITY,
                rgba=PROP_RGBA[k],
            )
        add_task_sensor(
            spec, "handle", mujoco.mjtSensor.mjSENS_FRAMEPOS, mujoco.mjtObj.mjOBJ_SITE, "handle"
        )
        add_task_sensor(
            spec,
            "open",
            mujoco.mjtSensor.mjSENS_JOINTPOS,
            mujoco.mjtObj.mjOBJ_JOINT,
            "drawer_slide",
        )

    def bind(self, model: mujoco.MjModel, num_envs: int) -> None:
        super().bind(model, num_envs)
        self._model = model
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "cabinet")
        self._mocap = model.body_mocapid[body]
        joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "drawer_slide")
        self.drawer_qpos_adr = int(model.jnt_qposadr[joint])
        self.drawer_dof_adr = int(model.jnt_dofadr[joint])
        self._prop_adr = np.array(
            [
                model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"prop{k}")]
                for k in range(4)
            ]
        )
        self.root = np.zeros((num_envs, 3))

    # -- episode -------------------------------------------------------------------------------
    def reset(
        self, env_ids: np.ndarray, rng: np.random.Generator, datas: list[mujoco.MjData]
    ) -> None:
        root = np.asarray(ROOT_CENTER) + rng.uniform(-1, 1, (len(env_ids), 3)) * ROOT_RANGE
        self.root[env_ids] = root
        grid = np.array([(sx, sy, 0.0) for sx in (-1, 1) for sy in (-1, 1)]) * PROP_SPACING
        for k, i in enumerate(env_ids):
            d = datas[i]
            d.mocap_pos[self._mocap] = root[k]
            for adr, offset in zip(self._prop_adr, grid, strict=True):
                d.qpos[adr : adr + 3] = root[k] + np.asarray(PROP_CENTER) + offset
                d.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)

    # -- per step ------------------------------------------------------------------------------
    @staticmethod
    def handle(r: Readings) -> np.ndarray:
        return r.extra["handle"]  # (N, 3)

    @staticmethod
    def opening(r: Readings) -> np.ndarray:
        return r.extra["open"][:, 0]  # (N,)

    def features(self, r: Readings) -> np.ndarray:
        to_goal = OPEN_MAX - self.opening(r)
        return np.concatenate(
            [finger_features(self.robot, r, self.handle(r)), to_goal[:, None]], axis=-1
        )

    def reward_terms(self, r: Readings) -> dict[str, np.ndarray]:
        robot = self.robot.name
        h, open_ = self.handle(r), self.opening(r)
        dist = finger_distances(self.robot, r, h)
        terms = finger_terms(dist, FINGER_WEIGHTS[robot], FINGER_EPS[robot], FINGER_DMIN)
        if robot == "franka":
            around = self._around(r, h)
            holds = around * ~self._leaves(dist)
            terms["around"] = AROUND_WEIGHT * around
        else:
            holds = self._kuka_holds(dist)
        terms["opened_bonus"] = OPENED_WEIGHT * 0.5 * (open_ > OPENED)
        terms["open"] = OPEN_WEIGHT * open_
        if self.pull:
            terms["pull"] = PULL_WEIGHT * holds * 2.0 * open_
        terms["goal_bonus"] = GOAL_WEIGHT * 0.5 * (OPEN_MAX - open_ <= GOAL_DIST)
        return terms

    @staticmethod
    def _around(r: Readings, h: np.ndarray) -> np.ndarray:
        """(N,) 0.5 where the handle is between the two finger points in height, else 0."""
        lz, rz, hz = r.points["lf"][:, 2], r.points["rf"][:, 2], h[:, 2]
        return 0.5 * ((np.minimum(lz, rz) < hz) & (hz < np.maximum(lz, rz)))

    @staticmethod
    def _leaves(dist: dict[str, np.ndarray]) -> np.ndarray:
        """(N,) Franka: either finger point is LEAVE_DIST or more from the handle."""
        return (np.maximum(dist["lf"], FINGER_DMIN) >= LEAVE_DIST) | (
            np.maximum(dist["rf"], FINGER_DMIN) >= LEAVE_DIST
        )

    @staticmethod
    def _kuka_holds(dist: dict[str, np.ndarray]) -> np.ndarray:
        """(N,) Kuka: the index and thumb tips are both within HOLD_DIST of the handle."""
        return (dist["index"] <= HOLD_DIST) & (dist["thumb"] <= HOLD_DIST)

    def success(self, r: Readings) -> np.ndarray:
        dist = finger_distances(self.robot, r, self.handle(r))
        holds = ~self._leaves(dist) if self.robot.name == "franka" else self._kuka_holds(dist)
        return holds * self.opening(r) >= SUCCESS_OPEN

    def criteria(self, r: Readings) -> dict[str, np.ndarray]:
        return {"opened": self.opening(r) >= SUCCESS_OPEN}

    # -- for constructed states and scripted tests ---------------------------------------------
    def set_opening(
        self, env_ids: np.ndarray, opening: np.ndarray | float, datas: list[mujoco.MjData]
    ) -> None:
        """Open the drawer of `env_ids` to `opening` (metres), at rest, the props moving with it."""
        opening = np.broadcast_to(opening, len(env_ids))
        for k, i in enumerate(env_ids):
            d = datas[i]
            shift = opening[k] - d.qpos[self.drawer_qpos_adr]
            d.qpos[self.drawer_qpos_adr] = opening[k]
            d.qvel[self.drawer_dof_adr] = 0.0
            for adr in self._prop_adr:
                d.qpos[adr] += shift
            mujoco.mj_forward(self._model, d)
