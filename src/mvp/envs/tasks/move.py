"""Move: as Pick, but the object must be brought to a goal point in 3-D, shown by a green
visual-only sphere (r = 0.04, on a mocap body) reset at (0.5, 0, 0.7) + U(-(0.1, 0.2, 0.1),
(0.1, 0.2, 0.1)). Episode length 500 steps; the object options of Pick apply.

og_d = ||goal - obj||; the goal bonus holds within 0.04 (Franka) / 0.06 (Kuka), success within
0.04 (Franka) / 0.0675 (Kuka). Features: Pick's finger features, then goal and goal - obj in
place of Pick's height to go (Franka 21, Kuka 36, as in the spec's sizes).

Option `carry_reward`, version 1's Move shaping (docs/tasks.md, "Versions"; the runs behind it:
docs/notes/move-shaping.md): a term `carry = 4.0 * clip(1 - og_d / og_d0, 0, 1)` (the weight:
MoveWeights.carry), paid while the object is held (a finger point within HELD_DIST of its
centre) and lifted, og_d0 being the goal distance at the episode's start. Why: the paper's goal
term, 1.28 / (0.04 + og_d), is nearly flat far from the goal (its slope at 0.3 m is a fourteenth
of its slope at 0.05 m), so a policy that has learned to lift the box earns almost as much
holding it where it was lifted as carrying it part way; every early-lifting FrankaMove run
stopped there ("parked"). The carry term pays the first centimetres toward the goal as much as
the last. Written once for both robots; None (the default) is the version's rule (v0 none, v1
on); `carry_reward=true` / `false` sets it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import mujoco
import numpy as np

from mvp.envs.robots import Robot
from mvp.envs.tasks.base import Readings, TrainingPreset, check_flag
from mvp.envs.tasks.goal import GoalSphere
from mvp.envs.tasks.pick import ROBOTS as PICK_ROBOTS
from mvp.envs.tasks.pick import Pick, PickWeights, in_hand

GOAL_CENTER = (0.5, 0.0, 0.7)
GOAL_RANGE = (0.1, 0.2, 0.1)
"""Goal reset: centre + U(-range, range) per axis."""


@dataclass(frozen=True)
class MoveWeights(PickWeights):
    """Move's reward weights: Pick's, and v1's `carry`."""

    carry: float = 4.0
    """x clip(1 - og_d / og_d0, 0, 1) while held and lifted (v1): up to this per step, at the
    goal; the paper's lift and goal bonus weight."""

    def terms(self) -> dict[str, float]:
        return super().terms() | {"carry": self.carry}


# Pick's setup with Move's weights, goal distances and critic on standardised returns (why, and
# what it changed: docs/notes/move-shaping.md; the Kuka's by analogy with the Franka's).
ROBOTS = {
    "franka": replace(
        PICK_ROBOTS["franka"],
        preset=TrainingPreset(2000, 1.5e-3, normalize_value=True),
        weights=MoveWeights(PICK_ROBOTS["franka"].weights.fingers),
        goal_bonus_dist=0.04,
        success_dist=0.04,
    ),
    "kuka": replace(
        PICK_ROBOTS["kuka"],
        preset=TrainingPreset(2000, 5e-4, normalize_value=True),
        weights=MoveWeights(PICK_ROBOTS["kuka"].weights.fingers),
        goal_bonus_dist=0.06,
        success_dist=0.0675,
    ),
}


class Move(GoalSphere, Pick):
    """Bring the object to the goal sphere. Options as Pick, and `carry_reward`."""

    state_arrays = ("goal", "object_start", "start_distance")
    robots = ROBOTS
    goal_feature_dim = 6  # goal, goal - obj (in place of Pick's height to go): Franka 21, Kuka 36

    def __init__(self, robot: Robot, carry_reward: bool | None = None, **options: Any):
        super().__init__(robot, **options)
        check_flag("carry_reward", carry_reward)
        if carry_reward is None:  # the version's rule
            carry_reward = self.version >= 1
        self.carry_reward = bool(carry_reward)
        """Whether the reward has the `carry` term (v1's Move shaping)."""

    def build(self, spec: mujoco.MjSpec) -> None:
        super().build(spec)
        self.build_goal(spec)

    def bind(self, model: mujoco.MjModel, num_envs: int) -> None:
        super().bind(model, num_envs)
        self.bind_goal(model, num_envs)
        self.start_distance = np.ones(num_envs)
        """(N,) og_d0: the goal distance of the object's centre of mass at the episode's start."""

    def reset(
        self, env_ids: np.ndarray, rng: np.random.Generator, datas: list[mujoco.MjData]
    ) -> None:
        super().reset(env_ids, rng, datas)
        goal = np.asarray(GOAL_CENTER) + rng.uniform(-1, 1, (len(env_ids), 3)) * GOAL_RANGE
        self.set_goal(env_ids, goal, datas)
        start = self.object_start[env_ids] + self.com_offset  # upright at reset
        self.start_distance[env_ids] = np.linalg.norm(goal - start, axis=-1)

    def points_of_interest(self, r: Readings) -> dict[str, np.ndarray]:
        return {**super().points_of_interest(r), "goal": self.goal.copy()}

    def goal_distance(self, r: Readings) -> np.ndarray:
        return np.linalg.norm(self.goal - self.object_pos(r), axis=-1)

    def to_goal_features(self, r: Readings) -> np.ndarray:
        obj = self.object_pos(r)
        return np.concatenate([self.goal, self.goal - obj], axis=-1)

    def raw_terms(self, r: Readings) -> dict[str, np.ndarray]:
        terms = super().raw_terms(r)
        if self.carry_reward:
            held = self.lifted(r) & in_hand(self.robot, r, self.object_pos(r))
            progress = 1.0 - self.goal_distance(r) / np.maximum(self.start_distance, 1e-6)
            terms["carry"] = np.clip(progress, 0.0, 1.0) * held
        return terms
