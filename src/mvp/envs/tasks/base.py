"""The task interface: what a task adds to the scene, how it resets, its reward terms and success.

A task is written once for both robots where it can be: the robot brings kinematics, names and
finger points; the task brings objects, resets, reward terms and the success condition.

A task's rules have a version (docs/tasks.md, "Versions"), part of its identity: `FrankaMove-v1`.
Version 1 is the benchmark; version 0, the first draft, stays for comparison. Each rule that
version 1 changed is also a task option whose default, None, means "as the version says", so one
rule can be compared on its own (`make_task("KukaCabinet", pull=False)`: v1 without its pull term).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from mvp.envs.robots import Robot

ACTION_PENALTY = 0.01
"""Every reward includes `-ACTION_PENALTY * sum(a^2)` over the clipped actions."""


@dataclass(frozen=True)
class TrainingPreset:
    """A task's PPO defaults for one robot (docs/tasks.md, "Presets"), taken by `mvp train`
    where the run names none and kept in the run's config."""

    iterations: int
    """PPO iterations of 256 envs x 32 steps (500: 4.1 M env steps)."""
    learning_rate: float
    """The paper's best learning rate for pixels with the MVP encoder (its protocol searches
    {5e-4, 1e-3, 1.5e-3}); used for every observation type unless overridden."""
    normalize_value: bool = False
    """From rules version 1 on, the critic fits standardised returns (`--ppo.normalize-value`);
    version 0 keeps the paper's learner."""


@dataclass(frozen=True)
class RobotSetup:
    """What a task sets for one robot (`Task.robots`): its PPO defaults, its reward weights, its
    start pose; a task's subclass adds its own per-robot numbers (distances, sizes)."""

    preset: TrainingPreset | None = None
    """The task's PPO defaults for this robot; None: a run gives --iterations and
    --learning-rate."""
    weights: Any = None
    """The reward weights: a frozen dataclass whose `terms()` maps each term to its weight."""
    lookout_pose: tuple[float, ...] | None = None
    """Arm joints of a start pose replacing the robot's default arm pose from rules version 1
    (the hand and gripper keep theirs); None: the robot's default."""


VERSIONS = (0, 1)
"""The versions of the task rules; the last is the benchmark (docs/tasks.md, "Versions")."""
VERSION = VERSIONS[-1]
ARM_TARGET_BOUND = 0.3
"""v1: each arm joint's target stays within this many radians of the joint as measured (the
Menagerie servos are force-limited: an arm stalled against the table would otherwise let its
accumulated targets run on to the joint limits, unseen by the policy)."""


def check_version(version: object) -> int:
    """`version` as a valid rule version, or a ValueError that lists the versions."""
    if isinstance(version, bool) or version not in VERSIONS:
        raise ValueError(
            f"unknown task version {version!r}; versions: {', '.join(map(str, VERSIONS))} "
            f"(v{VERSION} is the benchmark)"
        )
    return int(version)  # type: ignore[call-overload]


def check_flag(name: str, value: object) -> bool | None:
    """A true/false/None task option; not 1 / 0 (`--task-options pull=1` is a typo)."""
    if value is not None and not isinstance(value, bool):
        raise ValueError(f"{name} must be true, false or none (the version's rule), got {value!r}")
    return value


def inverse_distance(d: np.ndarray, eps: float, d_min: float = 0.0) -> np.ndarray:
    """`1 / (eps + max(d, d_min))`, the shape of every distance reward in PixMC."""
    return 1.0 / (eps + np.maximum(d, d_min))


@dataclass
class Readings:
    """One step's readings for all envs, parsed from the sensors."""

    q: np.ndarray
    """(N, dof) joint positions."""
    qd: np.ndarray
    """(N, dof) joint velocities."""
    points: dict[str, np.ndarray]
    """name -> (N, 3) world positions of the robot's points (Franka also `hand`: lf/rf midpoint)."""
    touch: np.ndarray
    """(N, n_arm_bodies) normal contact force on each arm link."""
    extra: dict[str, np.ndarray]
    """task sensor name -> (N, dim)."""


class Task:
    """Base class of the PixMC tasks. Subclasses set the class attributes and override the hooks."""

    name: str = ""
    episode_length: int = 500
    table: bool = True
    feature_dim: int = 0
    """Length of the oracle task features appended to proprio in `state`."""
    state_arrays: tuple[str, ...] = ()
    """Names of the per-env numpy arrays of task state (saved in env checkpoints)."""
    test_time_options: tuple[str, ...] = ()
    """Options that may differ at evaluation from training (`mvp eval --task-options`): they
    change what the scene holds, not the observation or action spaces, the robot or the rules
    (the paper's generalisation tests, section 6.2)."""
    variants: dict[str, tuple[str, ...]] = {}
    """Named sets of test-time options, `mvp eval --variants paper`: variant name -> options."""
    robots: dict[str, RobotSetup] = {}
    """robot name -> what the task sets for that robot (`RobotSetup`, or the task's subclass of
    it): the task's data per robot, in one place."""
    criteria_names: tuple[str, ...] = ()
    """Other success criteria the env reports beside `success` (`criteria`), e.g. the original
    PixMC code's where it differs from the spec's."""

    def __init__(self, robot: Robot, version: int = VERSION, arm_target_bound: float | None = None):
        """`version`: the rule version; `arm_target_bound`: radians an arm joint's target may
        lead the joint (None: the version's rule, v0 none, v1 ARM_TARGET_BOUND; 0: unbounded)."""
        self.robot = robot
        self.num_envs = 0
        self.version = check_version(version)
        if arm_target_bound is None:
            arm_target_bound = ARM_TARGET_BOUND if self.version >= 1 else 0.0
        if isinstance(arm_target_bound, bool) or not (
            isinstance(arm_target_bound, int | float) and arm_target_bound >= 0
        ):
            raise ValueError(
                f"arm_target_bound must be a number of radians >= 0 (0: unbounded, none: the "
                f"version's rule), got {arm_target_bound!r}"
            )
        self.arm_target_bound: float | None = float(arm_target_bound) or None
        """Radians an arm joint's target may lead the measured joint; None: unbounded."""

    @property
    def start_arm_pose(self) -> tuple[float, ...] | None:
        """The arm joints the episodes start from, if not the robot's default pose (v1 only)."""
        setup = self.robots.get(self.robot.name)
        return setup.lookout_pose if setup is not None and self.version >= 1 else None

    @property
    def id(self) -> str:
        """The task's name with its rule version, e.g. `FrankaMove-v1`."""
        return f"{self.name}-v{self.version}"

    # -- scene ---------------------------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec) -> None:
        """Add the task's bodies, markers and sensors to the scene spec."""

    def bind(self, model: mujoco.MjModel, num_envs: int) -> None:
        """Resolve ids in the compiled model and allocate per-env task state."""
        self.num_envs = num_envs

    # -- episode -------------------------------------------------------------------------------
    def reset(
        self, env_ids: np.ndarray, rng: np.random.Generator, datas: list[mujoco.MjData]
    ) -> None:
        """Sample the task state of the envs `env_ids` and write it into their MjData."""

    # -- per step ------------------------------------------------------------------------------
    def features(self, r: Readings) -> np.ndarray:
        """(N, feature_dim) oracle task features (world-frame positions)."""
        raise NotImplementedError

    @property
    def setup(self) -> Any:
        """What the task sets for this robot (`robots`)."""
        try:
            return self.robots[self.robot.name]
        except KeyError:
            raise ValueError(
                f"{type(self).__name__} has no setup for the robot {self.robot.name!r} "
                f"(its `robots` has {', '.join(self.robots) or 'none'})"
            ) from None

    @property
    def weights(self) -> Any:
        """This robot's reward weights (`RobotSetup.weights`)."""
        return self.setup.weights

    def raw_terms(self, r: Readings) -> dict[str, np.ndarray]:
        """Named unweighted reward terms (N,) each: an inverse distance, an indicator, an
        opening; `reward_terms` multiplies each by its weight."""
        raise NotImplementedError

    def reward_terms(
        self, r: Readings, raw: dict[str, np.ndarray] | None = None
    ) -> dict[str, np.ndarray]:
        """Named, weighted reward terms (N,) each (weight x raw term); the env adds the action
        penalty and sums them."""
        raw = self.raw_terms(r) if raw is None else raw
        weights = self.weights.terms()
        return {k: weights[k] * v for k, v in raw.items()}

    def success(self, r: Readings) -> np.ndarray:
        """(N,) bool: the task condition; success latches after it holds for 10 steps."""
        raise NotImplementedError

    def criteria(self, r: Readings) -> dict[str, np.ndarray]:
        """name -> (N,) bool for each of `criteria_names`; each latches like success."""
        return {}

    def points_of_interest(self, r: Readings) -> dict[str, np.ndarray]:
        """name -> (N, 3) world positions of what a policy must see to do the task (Reach: the
        goal; Cabinet: the handle; Pick: the object; Move: the object and the goal), for
        `PixMCEnv.points_in_view`."""
        return {}

    def terminated(self, r: Readings) -> np.ndarray:
        """(N,) bool: task-specific early ends (the env adds arm contact)."""
        return np.zeros(self.num_envs, dtype=bool)
