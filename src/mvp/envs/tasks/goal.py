"""The goal sphere that Reach and Move share: green, visual only, on a mocap body."""

from __future__ import annotations

import mujoco
import numpy as np

from mvp.envs.scene import add_marker

GOAL_RADIUS = 0.04
GOAL_RGBA = (0.466, 0.674, 0.188, 1.0)


class GoalSphere:
    """Mixin for tasks with a goal sphere; `goal` (N, 3) holds each env's goal position."""

    goal: np.ndarray

    def build_goal(self, spec: mujoco.MjSpec) -> None:
        add_marker(spec, "goal", GOAL_RADIUS, GOAL_RGBA)

    def bind_goal(self, model: mujoco.MjModel, num_envs: int) -> None:
        self._mocap = model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "goal")]
        self.goal = np.zeros((num_envs, 3))

    def set_goal(self, env_ids: np.ndarray, goal: np.ndarray, datas: list[mujoco.MjData]) -> None:
        """Place the goal of `env_ids` at `goal` (N, 3); also for constructed states in tests."""
        self.goal[env_ids] = goal
        for i in env_ids:
            datas[i].mocap_pos[self._mocap] = self.goal[i]
