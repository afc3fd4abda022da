"""Reach: bring the hand (Franka: the midpoint of the finger grasp points; Kuka: the index
fingertip) to a green goal sphere. Episode length 200 steps; the arm starts from a lookout pose
(`ROBOTS`: its lookout_pose) from which the wrist camera sees the goal range."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from mvp.envs.tasks.base import Readings, RobotSetup, Task, TrainingPreset, inverse_distance
from mvp.envs.tasks.goal import GoalSphere

GOAL_RANGE = (0.2, 0.3, 0.2)
"""Goal reset: centre + U(-range, range) per axis."""

DIST_EPS = 0.04
SUCCESS_DIST = 0.04


@dataclass(frozen=True)
class ReachWeights:
    """Reach's reward weights (docs/tasks.md, Reach): reward = sum of weight x raw term."""

    distance: float = 0.08
    """x 1 / (DIST_EPS + d): the dense pull toward the goal."""
    goal_bonus: float = 0.2
    """x 1 while the hand is within SUCCESS_DIST (the spec's 0.4 x 0.5)."""

    def terms(self) -> dict[str, float]:
        return {"distance": self.distance, "goal_bonus": self.goal_bonus}


@dataclass(frozen=True)
class ReachRobot(RobotSetup):
    """Reach's setup for one robot."""

    goal_center: tuple[float, float, float] = (0.5, 0.0, 0.7)
    """Centre of the goal's reset range (world frame)."""


ROBOTS = {
    "franka": ReachRobot(
        preset=TrainingPreset(500, 1e-3),
        weights=ReachWeights(),
        lookout_pose=(0.024, -1.232, -0.002, -2.086, -0.024, 1.978, 0.804),
        goal_center=(0.55, 0.0, 0.7),
    ),
    "kuka": ReachRobot(
        preset=TrainingPreset(500, 1.5e-3),
        weights=ReachWeights(),
        lookout_pose=(0.011, -0.88, 0.002, -1.549, -0.011, 1.348, 0.009),
        goal_center=(0.45, 0.0, 0.65),
    ),
}
"""Reach's per-robot setup. Its start pose (`lookout_pose`): the wrist camera at (0.85, 0, 0.9)
looking at (0.5, 0, 0.6), image up toward world up, behind and above the goal range, so that the
goal is in view at reset (Franka 0.89 of the resets, Kuka 0.97; from the robots' default poses,
whose hand starts inside the goal range, 0.53 and 0.83, 64 envs: docs/tasks.md, "What the
cameras see"; found with diagnostics/wrist_pose.py). The other tasks keep the default poses,
closer to the table, where their objects are larger in the image and already in view."""


class Reach(GoalSphere, Task):
    episode_length = 200
    robots = ROBOTS
    feature_dim = 9  # p, goal, goal - p
    state_arrays = ("goal",)

    def build(self, spec: mujoco.MjSpec) -> None:
        self.build_goal(spec)

    def bind(self, model: mujoco.MjModel, num_envs: int) -> None:
        super().bind(model, num_envs)
        self.bind_goal(model, num_envs)

    def reset(
        self, env_ids: np.ndarray, rng: np.random.Generator, datas: list[mujoco.MjData]
    ) -> None:
        center = np.asarray(self.setup.goal_center)
        goal = center + rng.uniform(-1, 1, (len(env_ids), 3)) * GOAL_RANGE
        self.set_goal(env_ids, goal, datas)

    def distance(self, r: Readings) -> np.ndarray:
        return np.linalg.norm(self.goal - r.points[self.robot.reach_point], axis=-1)

    def features(self, r: Readings) -> np.ndarray:
        p = r.points[self.robot.reach_point]
        return np.concatenate([p, self.goal, self.goal - p], axis=-1)

    def raw_terms(self, r: Readings) -> dict[str, np.ndarray]:
        d = self.distance(r)
        return {
            "distance": inverse_distance(d, DIST_EPS),
            "goal_bonus": (d <= SUCCESS_DIST).astype(np.float64),
        }

    def points_of_interest(self, r: Readings) -> dict[str, np.ndarray]:
        return {"goal": self.goal.copy()}

    def success(self, r: Readings) -> np.ndarray:
        return self.distance(r) <= SUCCESS_DIST
