"""Reach: bring the hand (Franka: the midpoint of the finger grasp points; Kuka: the index
fingertip) to a green goal sphere. Episode length 200 steps."""

from __future__ import annotations

import mujoco
import numpy as np

from mvp.envs.tasks.base import Readings, Task, inverse_distance
from mvp.envs.tasks.goal import GoalSphere

GOAL_CENTER = {"franka": (0.55, 0.0, 0.7), "kuka": (0.45, 0.0, 0.65)}
GOAL_RANGE = (0.2, 0.3, 0.2)
"""Goal reset: centre + U(-range, range) per axis."""

DIST_WEIGHT = 0.08  # dense pull toward the goal: DIST_WEIGHT / (DIST_EPS + d)
DIST_EPS = 0.04
BONUS_WEIGHT = 0.4  # BONUS_WEIGHT * 0.5 while the hand is within SUCCESS_DIST
SUCCESS_DIST = 0.04


class Reach(GoalSphere, Task):
    episode_length = 200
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
        center = np.asarray(GOAL_CENTER[self.robot.name])
        goal = center + rng.uniform(-1, 1, (len(env_ids), 3)) * GOAL_RANGE
        self.set_goal(env_ids, goal, datas)

    def distance(self, r: Readings) -> np.ndarray:
        return np.linalg.norm(self.goal - r.points[self.robot.reach_point], axis=-1)

    def features(self, r: Readings) -> np.ndarray:
        p = r.points[self.robot.reach_point]
        return np.concatenate([p, self.goal, self.goal - p], axis=-1)

    def reward_terms(self, r: Readings) -> dict[str, np.ndarray]:
        d = self.distance(r)
        return {
            "distance": DIST_WEIGHT * inverse_distance(d, DIST_EPS),
            "goal_bonus": BONUS_WEIGHT * 0.5 * (d <= SUCCESS_DIST),
        }

    def success(self, r: Readings) -> np.ndarray:
        return self.distance(r) <= SUCCESS_DIST
