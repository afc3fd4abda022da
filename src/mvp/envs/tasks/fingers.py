"""What the grasping tasks (Cabinet, Pick, Move) share: the finger points they reward and observe.

The Franka is rewarded through its two finger grasp points `lf`, `rf`; the Kuka through its four
fingertips `index`, `middle`, `ring`, `thumb`. Each point gets one inverse-distance term
`weight / (eps + max(d, d_min))` toward the task's target point (the drawer handle, the object):
the raw term `1 / (eps + max(d, d_min))` times the point's weight.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mvp.envs.robots import Robot
from mvp.envs.tasks.base import Readings, inverse_distance


def use_grasp_friction(spec: mujoco.MjSpec) -> None:
    """Elliptic friction cones with impratio 10 (the Allegro hand's own options, which the Kuka
    scene has already). With MuJoCo's default pyramidal cones and impratio 1, a held object
    creeps out of the Franka's weak grasp (the Menagerie gripper squeezes with 100 N/m times its
    opening: about 1 N per finger on a 4.5 cm box) within seconds."""
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0


def finger_points(robot: Robot) -> tuple[str, ...]:
    """The points a grasp is rewarded through: Franka lf, rf; Kuka index, middle, ring, thumb."""
    return robot.fingertips or ("lf", "rf")


def finger_feature_dim(robot: Robot) -> int:
    """Length of `finger_features`: Franka 15, Kuka 30."""
    n = len(finger_points(robot))
    return 3 * (2 * n + 1 + bool(robot.fingertips))


def finger_distances(robot: Robot, r: Readings, target: np.ndarray) -> dict[str, np.ndarray]:
    """point name -> (N,) distance from the point to `target` (N, 3)."""
    return {p: np.linalg.norm(target - r.points[p], axis=-1) for p in finger_points(robot)}


def finger_raw_terms(
    distances: dict[str, np.ndarray], eps: float, d_min: float
) -> dict[str, np.ndarray]:
    """One raw term `<point>_distance = 1 / (eps + max(d, d_min))` per finger point (its weight
    is the point's in the task's weights)."""
    return {f"{p}_distance": inverse_distance(d, eps, d_min) for p, d in distances.items()}


def finger_weights(weights: dict[str, float]) -> dict[str, float]:
    """Per-point weights as term weights: `<point>_distance` -> weight."""
    return {f"{p}_distance": w for p, w in weights.items()}


def finger_features(robot: Robot, r: Readings, target: np.ndarray) -> np.ndarray:
    """(N, 15 | 30) oracle features, world frame.

    Franka: lf, rf, target, target - lf, target - rf. Kuka: palm, the 4 tips, target,
    target - tips (tips in the order index, middle, ring, thumb)."""
    points = [r.points[p] for p in finger_points(robot)]
    palm = [r.points["palm"]] if robot.fingertips else []
    return np.concatenate([*palm, *points, target, *(target - p for p in points)], axis=-1)
