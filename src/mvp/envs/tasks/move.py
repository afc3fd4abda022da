"""Move: as Pick, but the object must be brought to a goal point in 3-D, shown by a green
visual-only sphere (r = 0.04, on a mocap body) reset at (0.5, 0, 0.7) + U(-(0.1, 0.2, 0.1),
(0.1, 0.2, 0.1)). Episode length 500 steps; the object options of Pick apply.

og_d = ||goal - obj||; the goal bonus holds within 0.04 (Franka) / 0.06 (Kuka), success within
0.04 (Franka) / 0.0675 (Kuka). Features: Pick's finger features, then goal and goal - obj in
place of Pick's height to go (Franka 21, Kuka 36, as in the spec's sizes).
"""

from __future__ import annotations

import mujoco
import numpy as np

from mvp.envs.tasks.base import Readings
from mvp.envs.tasks.goal import GoalSphere
from mvp.envs.tasks.pick import Pick

GOAL_CENTER = (0.5, 0.0, 0.7)
GOAL_RANGE = (0.1, 0.2, 0.1)
"""Goal reset: centre + U(-range, range) per axis."""
GOAL_BONUS_DIST = {"franka": 0.04, "kuka": 0.06}  # goal bonus within this distance
SUCCESS_DIST = {"franka": 0.04, "kuka": 0.0675}


class Move(GoalSphere, Pick):
    """Bring the object to the goal sphere. Options as Pick."""

    success_dist = SUCCESS_DIST
    goal_bonus_dist = GOAL_BONUS_DIST
    goal_feature_dim = 6  # goal, goal - obj (in place of Pick's height to go): Franka 21, Kuka 36

    def build(self, spec: mujoco.MjSpec) -> None:
        super().build(spec)
        self.build_goal(spec)

    def bind(self, model: mujoco.MjModel, num_envs: int) -> None:
        super().bind(model, num_envs)
        self.bind_goal(model, num_envs)

    def reset(
        self, env_ids: np.ndarray, rng: np.random.Generator, datas: list[mujoco.MjData]
    ) -> None:
        super().reset(env_ids, rng, datas)
        goal = np.asarray(GOAL_CENTER) + rng.uniform(-1, 1, (len(env_ids), 3)) * GOAL_RANGE
        self.set_goal(env_ids, goal, datas)

    def goal_distance(self, r: Readings) -> np.ndarray:
        return np.linalg.norm(self.goal - self.object_pos(r), axis=-1)

    def to_goal_features(self, r: Readings) -> np.ndarray:
        obj = self.object_pos(r)
        return np.concatenate([self.goal, self.goal - obj], axis=-1)
