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

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from mvp.envs.assets.cabinet import OPEN_MAX, PROP_CENTER, PROP_SPACING, add_cabinet
from mvp.envs.robots import Robot
from mvp.envs.scene import add_task_sensor
from mvp.envs.tasks.base import Readings, RobotSetup, Task, TrainingPreset, check_flag
from mvp.envs.tasks.fingers import (
    finger_distances,
    finger_feature_dim,
    finger_features,
    finger_raw_terms,
    finger_weights,
    use_grasp_friction,
)

ROOT_CENTER = (0.05, 0.0, 0.45)
ROOT_RANGE = (0.075, 0.075, 0.05)
"""Cabinet root reset: centre + U(-range, range) per axis."""
FINGER_DMIN = 0.008
"""Finger terms: weight / (finger_eps + max(d, FINGER_DMIN)), finger_eps per robot."""
OPENED = 0.01
LEAVE_DIST = 0.04  # Franka: the fingers "leave" the handle when either is this far from it
GOAL_DIST = 0.1


@dataclass(frozen=True)
class CabinetWeights:
    """Cabinet's reward weights for one robot (docs/tasks.md, Cabinet): reward = sum of weight
    x raw term."""

    fingers: dict[str, float]
    """finger point -> weight of its pull toward the handle (x 1 / (eps + max(d, 0.008)))."""
    pull: float
    """x (hand on the handle) x open: opening while holding the handle. Franka 3.0 (the spec's
    3.0 x around x (1 - leaves) x 2 open, around being 0.5); Kuka 6.0 (v1's 3.0 x holds x 2 open,
    holds being 1)."""
    around: float = 0.0
    """Franka: x 1 while the handle is between the finger points in height (the spec's 1.0 x
    0.5); the Kuka reward has no such term."""
    opened_bonus: float = 1.0
    """x 1 once the drawer is open more than OPENED (the spec's 2.0 x 0.5)."""
    open: float = 6.0
    """x open (metres): dense reward for every centimetre opened."""
    goal_bonus: float = 1.0
    """x 1 within GOAL_DIST of fully open (the spec's 2.0 x 0.5)."""

    def terms(self) -> dict[str, float]:
        terms = finger_weights(self.fingers)
        if self.around:
            terms["around"] = self.around
        return terms | {
            "opened_bonus": self.opened_bonus,
            "open": self.open,
            "pull": self.pull,
            "goal_bonus": self.goal_bonus,
        }


@dataclass(frozen=True)
class CabinetRobot(RobotSetup):
    """Cabinet's setup for one robot."""

    finger_eps: float = 0.04
    """Finger terms: weight / (finger_eps + max(d, FINGER_DMIN))."""


# The critic on standardised returns: returns reach the thousands, where the paper's value clip
# (0.1 per update) leaves the critic's error large (docs/notes/oracle-v1.md).
ROBOTS = {
    "franka": CabinetRobot(
        preset=TrainingPreset(1000, 1e-3, normalize_value=True),
        weights=CabinetWeights({"lf": 0.06, "rf": 0.06}, pull=3.0, around=0.5),
        finger_eps=0.016,
    ),
    "kuka": CabinetRobot(
        preset=TrainingPreset(1000, 5e-4, normalize_value=True),
        # The thumb counts double: it opposes the three fingers.
        weights=CabinetWeights(
            {"index": 0.04, "middle": 0.04, "ring": 0.04, "thumb": 0.08}, pull=6.0
        ),
        finger_eps=0.04,
    ),
}

SUCCESS_OPEN = 0.32
"""Success: open >= SUCCESS_OPEN with the hand on the handle (Franka: neither finger leaves;
Kuka: index and thumb within HOLD_DIST)."""
HOLD_DIST = 0.04


class Cabinet(Task):
    table = False
    episode_length = 500
    robots = ROBOTS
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
        # The hand conditions, chosen once per robot: of the success (Franka: neither finger
        # leaves the handle; Kuka: index and thumb tips on it) and of the pull term (Franka: the
        # fingers also around the handle; Kuka: as its success).
        franka = robot.name == "franka"
        self._holds = self._franka_holds if franka else self._kuka_holds
        self._grips = self._franka_grips if franka else self._kuka_holds

    # -- scene ---------------------------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec) -> None:
        use_grasp_friction(spec)
        add_cabinet(spec, ROOT_CENTER)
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

    def raw_terms(self, r: Readings) -> dict[str, np.ndarray]:
        h, open_ = self.handle(r), self.opening(r)
        dist = finger_distances(self.robot, r, h)
        terms = finger_raw_terms(dist, self.setup.finger_eps, FINGER_DMIN)
        if self.weights.around:
            terms["around"] = self._around(r, h).astype(np.float64)
        terms["opened_bonus"] = (open_ > OPENED).astype(np.float64)
        terms["open"] = open_
        if self.pull:
            terms["pull"] = self._grips(r, dist) * open_
        terms["goal_bonus"] = (OPEN_MAX - open_ <= GOAL_DIST).astype(np.float64)
        return terms

    @staticmethod
    def _around(r: Readings, h: np.ndarray) -> np.ndarray:
        """(N,) bool: the handle is between the two finger points in height."""
        lz, rz, hz = r.points["lf"][:, 2], r.points["rf"][:, 2], h[:, 2]
        return (np.minimum(lz, rz) < hz) & (hz < np.maximum(lz, rz))

    @staticmethod
    def _leaves(dist: dict[str, np.ndarray]) -> np.ndarray:
        """(N,) Franka: either finger point is LEAVE_DIST or more from the handle."""
        return (np.maximum(dist["lf"], FINGER_DMIN) >= LEAVE_DIST) | (
            np.maximum(dist["rf"], FINGER_DMIN) >= LEAVE_DIST
        )

    @classmethod
    def _franka_holds(cls, r: Readings, dist: dict[str, np.ndarray]) -> np.ndarray:
        """(N,) the Franka success's hand condition: neither finger point leaves the handle."""
        return ~cls._leaves(dist)

    @classmethod
    def _franka_grips(cls, r: Readings, dist: dict[str, np.ndarray]) -> np.ndarray:
        """(N,) the Franka pull term's condition: the handle between the fingers in height and
        neither finger leaving it."""
        return cls._around(r, cls.handle(r)) & ~cls._leaves(dist)

    @staticmethod
    def _kuka_holds(r: Readings, dist: dict[str, np.ndarray]) -> np.ndarray:
        """(N,) Kuka: the index and thumb tips are both within HOLD_DIST of the handle."""
        return (dist["index"] <= HOLD_DIST) & (dist["thumb"] <= HOLD_DIST)

    def success(self, r: Readings) -> np.ndarray:
        dist = finger_distances(self.robot, r, self.handle(r))
        return self._holds(r, dist) * self.opening(r) >= SUCCESS_OPEN

    def points_of_interest(self, r: Readings) -> dict[str, np.ndarray]:
        return {"handle": self.handle(r).copy()}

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
