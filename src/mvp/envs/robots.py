"""Robot definitions: a Menagerie model plus the names and numbers a task needs.

A robot is kinematics and names; tasks never index into a model by number. Every joint, actuator,
body and point is looked up by name when the scene is compiled, so a newer Menagerie model with the
same names works unchanged.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from mvp.envs.assets import menagerie_spec


@dataclass(frozen=True)
class ActionDim:
    """One action dimension: a delta-position target driving one actuator."""

    actuator: str
    """Actuator driven by this dimension."""
    joints: tuple[str, ...]
    """Joints whose position is this target (several when one actuator drives a coupled pair)."""
    speed_scale: float = 1.0
    """Multiplies `dt * action_scale` in the delta-target rule."""
    ctrl_scale: float = 1.0
    """ctrl = ctrl_scale * target (the Franka gripper maps metres to its 0..255 command)."""


@dataclass(frozen=True)
class Point:
    """A named point fixed to a body, e.g. a finger grasp point; becomes a site and a sensor."""

    body: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Camera:
    """A camera fixed to a body; `xyaxes`: the image right and up directions in the body frame."""

    body: str
    pos: tuple[float, float, float]
    xyaxes: tuple[float, float, float, float, float, float]
    fovy: float = 105.0


@dataclass(frozen=True)
class Robot:
    """Everything a task needs to know about one robot."""

    name: str
    build_spec: Callable[[], mujoco.MjSpec]
    """Returns a fresh spec of the robot alone (base at the origin)."""
    base_body: str
    joints: tuple[str, ...]
    """Every DoF in proprio order."""
    default_q: tuple[float, ...]
    """Default joint positions, one per entry of `joints` (clamped to the limits)."""
    actions: tuple[ActionDim, ...]
    points: dict[str, Point]
    """Named points: Franka `lf`, `rf` (finger grasp points); Kuka `index`, `middle`, `ring`,
    `thumb` (fingertips) and `palm`."""
    reach_point: str
    """The point a reach task brings to the goal (`hand` = midpoint of lf and rf for the Franka)."""
    wrist_camera: Camera
    arm_bodies: tuple[str, ...]
    """Bodies whose contact ends an episode (arm links, not the hand or fingers)."""
    base_pos: tuple[float, float, float] = (1.0, 0.0, 0.0)
    base_yaw: float = np.pi
    """The base faces -x, toward the table."""
    fingertips: tuple[str, ...] = field(default=())
    """Fingertip points in the order tasks use them (index, middle, ring, thumb for the Kuka)."""
    arm_actions: int = 7
    """The first `arm_actions` action dimensions drive the arm's joints; the rest the gripper or
    hand."""

    @property
    def action_dim(self) -> int:
        return len(self.actions)

    @property
    def dof(self) -> int:
        return len(self.joints)


def _franka_spec() -> mujoco.MjSpec:
    return menagerie_spec("franka_emika_panda", "panda")


def _kuka_spec() -> mujoco.MjSpec:
    arm = menagerie_spec("kuka_iiwa_14", "iiwa14")
    hand = menagerie_spec("wonik_allegro", "right_hand")
    # The Allegro hand's own options; attach() does not carry options over.
    arm.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    arm.option.impratio = 10
    # The hand's own file lays the palm sideways (quat 0 1 0 1) for its stand-alone scene;
    # mounted on the flange, the fingers must point out along the flange axis, with the palm box
    # (it spans z in [-0.095, 0] of the palm frame) resting on the flange.
    palm = hand.body("palm")
    # The fingers flex toward palm +x (the palm side); at the default pose that side faces down,
    # toward the table, and the wrist camera sits on the back of the hand (palm -x).
    palm.quat = [1.0, 0.0, 0.0, 0.0]
    palm.pos = [0.0, 0.0, 0.095]
    arm.attach(hand, prefix="allegro/", site=arm.site("attachment_site"))
    arm.add_exclude(bodyname1="link7", bodyname2="allegro/palm")
    # The thumb's base sits at the palm's flange end: turned into opposition (thj0 above ~1),
    # its proximal link sweeps over link 7's flange cover, which a real mount's adapter plate
    # clears. Without these excludes that self-contact counts as an arm collision and ends the
    # episode whenever the hand closes the thumb (docs/tasks.md).
    for thumb in ("th_base", "th_proximal"):
        arm.add_exclude(bodyname1="link7", bodyname2=f"allegro/{thumb}")
    return arm


_FRANKA_ARM = tuple(f"joint{i}" for i in range(1, 8))

FRANKA = Robot(
    name="franka",
    build_spec=_franka_spec,
    base_body="link0",
    joints=(*_FRANKA_ARM, "finger_joint1", "finger_joint2"),
    # The spec's IsaacGym pose points this model's hand away from the table; this one puts the
    # hand at (0.62, 0, 0.72) looking 40 degrees down toward -x, fingers open (0.035).
    default_q=(0.008, -0.861, 0.072, -2.161, -0.01, 2.196, 0.868, 0.035, 0.035),
    actions=(
        *(ActionDim(f"actuator{i}", (f"joint{i}",)) for i in range(1, 8)),
        # One tendon actuator opens both fingers; its 0..255 command spans 0..0.04 m per finger.
        ActionDim(
            "actuator8",
            ("finger_joint1", "finger_joint2"),
            speed_scale=0.1,
            ctrl_scale=255.0 / 0.04,
        ),
    ),
    # Grasp points at the centre of the Menagerie fingertip pads (finger frame).
    points={
        "lf": Point("left_finger", (0.0, 0.0055, 0.0445)),
        "rf": Point("right_finger", (0.0, 0.0055, 0.0445)),
    },
    reach_point="hand",
    # On the back of the hand, between the finger slides, looking out along the fingers.
    wrist_camera=Camera("hand", (0.055, 0.0, 0.03), (0.0, 1.0, 0.0, 0.966, 0.0, 0.259)),
    arm_bodies=tuple(f"link{i}" for i in range(1, 8)),
)

_KUKA_ARM = tuple(f"joint{i}" for i in range(1, 8))
_ALLEGRO = tuple(f"allegro/{f}j{i}" for f in ("ff", "mf", "rf", "th") for i in range(4))

KUKA = Robot(
    name="kuka",
    build_spec=_kuka_spec,
    base_body="base",
    joints=(*_KUKA_ARM, *_ALLEGRO),
    # As for the Franka: the index tip at (0.58, 0, 0.72) looking 40 degrees down toward -x;
    # hand joints at 0 clamped to their limits.
    default_q=(0.057, -0.477, -0.158, -1.507, 0.022, 1.214, -0.117) + (0.0,) * 16,
    actions=(
        *(ActionDim(f"actuator{i}", (f"joint{i}",)) for i in range(1, 8)),
        *(
            ActionDim(f"allegro/{f}a{i}", (f"allegro/{f}j{i}",))
            for f in ("ff", "mf", "rf", "th")
            for i in range(4)
        ),
    ),
    # Centres of the Menagerie fingertip capsules, and the middle of the palm box.
    points={
        "index": Point("allegro/ff_tip", (0.0, 0.0, 0.019)),
        "middle": Point("allegro/mf_tip", (0.0, 0.0, 0.019)),
        "ring": Point("allegro/rf_tip", (0.0, 0.0, 0.019)),
        "thumb": Point("allegro/th_tip", (0.0, 0.0, 0.035)),
        "palm": Point("allegro/palm", (-0.0093, 0.0, -0.0475)),
    },
    reach_point="index",
    # On the back of the hand (palm -x), looking out along the fingers, tilted 15 degrees toward
    # them; image up is away from the palm.
    wrist_camera=Camera("allegro/palm", (-0.06, 0.0, 0.0), (0.0, -1.0, 0.0, -0.966, 0.0, 0.259)),
    arm_bodies=tuple(f"link{i}" for i in range(1, 8)),
    fingertips=("index", "middle", "ring", "thumb"),
)

ROBOTS: dict[str, Robot] = {"franka": FRANKA, "kuka": KUKA}
