"""The cabinet of the Cabinet tasks, built with MjSpec (the original used the Sektion cabinet of
IsaacGymEnvs): a carcass of 2 cm panels, 0.4 m deep, 0.6 m wide and 0.9 m tall; a top drawer on
a slide joint along +x (toward the robot), range [0, OPEN_MAX], damping 10 N s/m; a horizontal
handle bar (2 cm deep, 20 cm wide, 4 cm tall, on two standoffs 5 cm in front of the drawer
front) that the fingers can close around; 4 prop boxes of 8 cm, density 400, free bodies placed
in the drawer at reset. The root is a mocap body, so that each env places its own cabinet
(docs/tasks.md, Cabinet; the task's rules are in mvp.envs.tasks.cabinet)."""

from __future__ import annotations

import mujoco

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


def add_cabinet(spec: mujoco.MjSpec, root_pos: tuple[float, float, float]) -> None:
    """Add the cabinet (mocap root `cabinet`, body `drawer` on joint `drawer_slide`, geom and
    site `handle`) and its props (free bodies `prop0` ... `prop3`) to the scene spec."""
    box = mujoco.mjtGeom.mjGEOM_BOX
    root = spec.worldbody.add_body(name="cabinet", mocap=True, pos=list(root_pos))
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
