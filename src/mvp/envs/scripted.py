"""Scripted solvers: privileged-state controllers that solve the PixMC tasks through the policy's
own action interface (delta joint-position targets, clipped to [-1, 1]).

    env = PixMCEnv("FrankaPick", num_envs=8, obs=("state",))
    solver = make_solver(env)
    obs = env.reset(seed=0)
    for _ in range(env.episode_length):
        obs, reward, terminated, truncated, info = env.step(solver.act())

They read the true state from `env.datas[i]` and steer one point of the hand (Franka: the
midpoint of the finger grasp points; Reach: the robot's reach point) with
damped-least-squares differential inverse kinematics on the MuJoCo Jacobians (`mj_jac`),
position and hand orientation together. Each task is a small phase machine per env (approach,
descend, close, lift / pull, hold), restarted when the env's episode restarts. They exist to
check that the tasks are solvable with the chosen physics (contacts, drawer, reach) and to give
reference success rates (`mvp solve`); they are not part of the benchmark. The Kuka Pick and
Move solvers steer the palm point, palm down, and close a power grasp (fingers on one side of the
object, the opposed thumb on the other); KukaCabinet hooks curled fingers behind the handle.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from mvp.envs.core import POLICY_DT, PixMCEnv
from mvp.envs.tasks.cabinet import Cabinet
from mvp.envs.tasks.move import Move
from mvp.envs.tasks.pick import Pick
from mvp.envs.tasks.reach import Reach

IK_DAMPING = 0.05
"""Damping lambda of the least-squares solve: dq = J^T (J J^T + lambda^2 I)^-1 e."""
ROT_WEIGHT = 0.3
"""Metres of position error one radian of orientation error counts as."""
FAST, SLOW = 0.008, 0.004
PULL = 0.002
"""Drawer pulling speed (m per step): the gripper holds the handle by friction only."""
OFFSET_GAIN = 0.05
MAX_JOINT_STEP = 0.02
"""Largest planned joint step per policy step (rad): keeps the servos out of their force limits
(the Menagerie Franka wrist servos saturate at 12 N m and then chatter)."""
"""Largest Cartesian step per policy step (m): free motion / near the object."""

# Hand orientations (columns: the hand frame axes in the world).
_DOWN_Y = np.array([[-1.0, 0, 0], [0, 1, 0], [0, 0, -1]]).T  # approach -z, fingers open along y
_FRONT_Z = np.array([[0, -1.0, 0], [0, 0, 1], [-1, 0, 0]]).T  # approach -x, fingers open along z


def rotation_error(rot: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(3,) axis-angle-like error turning `rot` toward `target` (both 3 x 3, world frame)."""
    return 0.5 * np.cross(rot.T, target.T).sum(axis=0)


def dls(jac: np.ndarray, err: np.ndarray, damping: float = IK_DAMPING) -> np.ndarray:
    """Damped least squares: the joint step that best moves the task error `err` to zero."""
    jjt = jac @ jac.T
    return jac.T @ np.linalg.solve(jjt + damping**2 * np.eye(len(jjt)), err)


@dataclass
class Command:
    """What one env's hand should do this step."""

    pos: np.ndarray
    """(3,) target of the controlled point."""
    rot: np.ndarray | None
    """(3, 3) target orientation of the hand body, or None to leave it free."""
    grip: np.ndarray
    """Franka: (1,) gripper action (+1 open, -1 close); Kuka: (16,) hand joint targets."""
    speed: float = FAST
    rot_weight: float = ROT_WEIGHT
    """Metres of position error one radian of orientation error counts as."""


class Solver:
    """Base of the scripted solvers: a phase per env, inverse kinematics for the arm."""

    point = "hand"
    """Robot point steered by the IK (the Franka `hand`; Reach: the robot's reach point)."""

    def __init__(self, env: PixMCEnv):
        self.env = env
        m, robot = env.model, env.robot
        self.kuka = robot.name == "kuka"
        sites = ["lf", "rf"] if self.point == "hand" else [self.point]
        self.sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"point:{s}") for s in sites]
        self.body = int(m.site_bodyid[self.sites[0]])
        hand = "allegro/palm" if self.kuka else "hand"
        self.hand = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, hand)
        self.arm = k = robot.arm_actions  # the first k actions drive the arm's k joints
        joints = env.action_joints[:k]
        self.arm_dofs = env.qvel_addresses[joints]
        self.arm_qpos = env.qpos_addresses[joints]
        self.step = env.target_step
        # Position servos: force = kp (target - q) - kv qd. Tracking q_des at velocity qd_des
        # against the bias force (gravity, Coriolis) needs target = q_des + (bias + kv qd_des) / kp.
        actuators = env.actuator_ids[:k]
        self.arm_kp = m.actuator_gainprm[actuators, 0]
        self.arm_kv = -m.actuator_biasprm[actuators, 2]
        self.phase = np.zeros(env.num_envs, dtype=np.int64)
        self.phase_step = np.zeros(env.num_envs, dtype=np.int64)
        self.offset = np.zeros((env.num_envs, 3))
        self.q_des = np.zeros((env.num_envs, k))
        """The arm configuration the IK plans on (the measured arm lags it)."""
        self._scratch = mujoco.MjData(m)
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))

    # -- per task ------------------------------------------------------------------------------
    def command(self, i: int) -> Command:
        """This step's command for env i; may advance `self.phase[i]`."""
        raise NotImplementedError

    # -- the loop ------------------------------------------------------------------------------
    def act(self) -> np.ndarray:
        """(N, A) actions in [-1, 1] for the env's current state."""
        env = self.env
        new = env.episode_step == 0
        self.phase[new] = 0
        self.phase_step[new] = 0
        for i in np.flatnonzero(new):
            self.q_des[i] = env.datas[i].qpos[self.arm_qpos]
            self.offset[i] = 0.0
        actions = np.zeros((env.num_envs, env.action_dim))
        for i in range(env.num_envs):
            before = self.phase[i]
            cmd = self.command(i)
            self.phase_step[i] = 0 if self.phase[i] != before else self.phase_step[i] + 1
            actions[i] = self._action(i, cmd)
        return np.clip(actions, -1.0, 1.0)

    def _action(self, i: int, cmd: Command) -> np.ndarray:
        env, m, d, s = self.env, self.env.model, self.env.datas[i], self._scratch
        # Differential IK at the planned configuration, so that the servo lag does not feed back.
        s.qpos[:] = d.qpos
        s.qpos[self.arm_qpos] = self.q_des[i]
        mujoco.mj_kinematics(m, s)
        mujoco.mj_comPos(m, s)
        p = s.site_xpos[self.sites].mean(axis=0)
        # Integral correction for what the servos leave (sag, contact forces), so that the
        # measured point reaches the command to a fraction of a millimetre.
        measured = env.readings.points[self.point][i]
        self.offset[i] = np.clip(self.offset[i] + OFFSET_GAIN * (cmd.pos - measured), -0.01, 0.01)
        err_p = cmd.pos + self.offset[i] - p
        norm = np.linalg.norm(err_p)
        if norm > cmd.speed:
            err_p *= cmd.speed / norm
        mujoco.mj_jac(m, s, self._jacp, self._jacr, p, self.body)
        jac, err = self._jacp[:, self.arm_dofs], err_p
        if cmd.rot is not None:
            rot = s.xmat[self.hand].reshape(3, 3)
            err_r = np.clip(rotation_error(rot, cmd.rot), -0.1, 0.1)
            w = cmd.rot_weight
            jac = np.vstack([jac, w * self._jacr[:, self.arm_dofs]])
            err = np.concatenate([err_p, w * err_r])
        lo, hi = env.target_lower[: self.arm], env.target_upper[: self.arm]
        dq = dls(jac, err)
        dq *= min(1.0, MAX_JOINT_STEP / np.abs(dq).max(initial=1e-12))
        q_des = np.clip(self.q_des[i] + dq, lo, hi)
        qd_des = (q_des - self.q_des[i]) / POLICY_DT
        self.q_des[i] = q_des
        return self._servo_action(i, qd_des, cmd.grip)

    def _servo_action(self, i: int, qd_des: np.ndarray, grip: np.ndarray) -> np.ndarray:
        """Actions that make the arm servos track `q_des` (at `qd_des`) and the hand `grip`."""
        env, d = self.env, self.env.datas[i]
        target = self.q_des[i] + (d.qfrc_bias[self.arm_dofs] + self.arm_kv * qd_des) / self.arm_kp
        k, step = self.arm, self.step
        a = np.zeros(env.action_dim)
        a[:k] = (target - env.targets[i, :k]) / step[:k]
        if self.kuka:  # the hand's joints: targets, like the arm's
            a[k:] = (grip - env.targets[i, k:]) / step[k:]
        else:  # the gripper's one action: open or close
            a[k] = grip[0]
        return a

    def advance(self, i: int, done: bool, timeout: int) -> None:
        """Go to the next phase when `done`, or after `timeout` steps in this one."""
        if done or self.phase_step[i] >= timeout:
            self.phase[i] += 1

    def near(self, i: int, target: np.ndarray, tol: float) -> bool:
        return bool(np.linalg.norm(target - self.env.readings.points[self.point][i]) < tol)


OPEN = np.array([1.0])
CLOSE = np.array([-1.0])
CLOSE_STEPS = 12
"""Steps the Franka gripper gets to close (it needs 4 at full speed, then squeezes)."""


class ReachSolver(Solver):
    def __init__(self, env: PixMCEnv):
        self.point = env.robot.reach_point
        super().__init__(env)

    def command(self, i: int) -> Command:
        goal = self.env.task.goal[i]
        return Command(goal, None, OPEN if not self.kuka else self.env.targets[i, self.arm :])


class PickSolver(Solver):
    """Approach above the object, descend, close, lift to the goal, hold."""

    hover = 0.1

    def __init__(self, env: PixMCEnv):
        super().__init__(env)
        self.grasped = np.zeros((env.num_envs, 3))
        self.hold = np.zeros((env.num_envs, 3))

    def target(self, i: int, obj: np.ndarray) -> np.ndarray:
        """Where the object should go (Pick: straight up to the goal height)."""
        return np.array([self.grasped[i, 0], self.grasped[i, 1], 0.8])

    def carry(self, i: int, obj: np.ndarray, p: np.ndarray) -> None:
        """Lift / carry: move the held hand by the object's remaining error; next phase there."""
        target = self.target(i, obj)
        self.hold[i] = p + target - obj
        self.advance(i, bool(np.linalg.norm(target - obj) < 0.01), 250)

    def command(self, i: int) -> Command:
        obj = self.env.task.object_pos(self.env.readings)[i]
        p = self.env.readings.points[self.point][i]
        phase = self.phase[i]
        if phase == 0:  # above the object, hand open
            goal = obj + (0, 0, self.hover)
            self.advance(i, self.near(i, goal, 0.01), 120)
            return Command(goal, _DOWN_Y, OPEN)
        if phase == 1:  # down around it, the finger pads level with its centre
            self.advance(i, self.near(i, obj, 0.004), 60)
            return Command(obj, _DOWN_Y, OPEN, SLOW)
        if phase == 2:  # close
            self.grasped[i] = obj
            self.hold[i] = obj
            self.advance(i, False, CLOSE_STEPS)
            return Command(self.hold[i], _DOWN_Y, CLOSE, SLOW)
        if phase == 3:
            self.carry(i, obj, p)
        # Then hold still. The orientation is loosely held: the hand may tilt where the arm
        # reaches no higher upright.
        return Command(self.hold[i], _DOWN_Y, CLOSE, SLOW, rot_weight=0.05)


class _ToGoal:
    """Move: carry the object to the task's goal point instead of straight up."""

    env: PixMCEnv

    def target(self, i: int, obj: np.ndarray) -> np.ndarray:
        return self.env.task.goal[i]


class MoveSolver(_ToGoal, PickSolver):
    pass


# -- Kuka (Allegro hand) ------------------------------------------------------------------------
def _palm_down(tilt: float) -> np.ndarray:
    """Allegro palm frame (columns: palm axes in the world): the palm side (+x, toward which the
    fingers flex) facing down, the fingers (+z) pointing away from the robot (-x), tilted down
    by `tilt` rad, the thumb side (+y) toward -y."""
    z = np.array([-np.cos(tilt), 0.0, -np.sin(tilt)])
    x = np.array([np.sin(tilt), 0.0, -np.cos(tilt)])
    return np.stack([x, np.cross(z, x), z], axis=1)


_KUKA_DOWN = _palm_down(0.7)
# Hand joint targets, in the order ff j0-3, mf j0-3, rf j0-3, th j0-3.
_KUKA_OPEN = np.array([0.0] * 12 + [0.263, 0.0, 0.0, 0.0])  # thumb turned aside
_KUKA_THUMB_IN = np.array([0.0] * 12 + [1.396, 0.0, 0.0, 0.0])  # thumb in opposition
_KUKA_CLOSED = np.array([0.0, 1.2, 1.2, 1.2] * 3 + [1.396, 0.8, 0.8, 0.8])
_KUKA_PALM_SITE = np.array([-0.009, 0.0, -0.047])
"""The `palm` point in the palm frame (the middle of the palm box)."""
_KUKA_GRASP_CENTRE = np.array([0.07, 0.0, 0.0])
"""Where the object's centre is placed in the palm frame before closing: 6 cm out from the palm
face (which is at x = 0.011), level with the knuckles, so that the palm does not press on the
object and the fingers curl down over its far side while the thumb comes under its near side."""


@dataclass
class _KukaHand:
    """Hand joint targets of one Kuka grasp, in the order it uses them."""

    open: np.ndarray
    thumb_in: np.ndarray
    closed: np.ndarray


def _kuka_grasp(
    solver: Solver,
    i: int,
    grasp: np.ndarray,
    close_at: np.ndarray,
    rot: np.ndarray,
    hand: _KukaHand,
    hover: float,
) -> Command | None:
    """Phases 0-3 that the Kuka grasps share: the palm point `hover` above `grasp` with the hand
    open, down to `grasp`, the thumb turned in, then closed (at `close_at`); None after."""
    phase = solver.phase[i]
    if phase == 0:
        goal = grasp + (0, 0, hover)
        solver.advance(i, solver.near(i, goal, 0.01), 150)
        return Command(goal, rot, hand.open)
    if phase == 1:
        solver.advance(i, solver.near(i, grasp, 0.005), 80)
        return Command(grasp, rot, hand.open, SLOW)
    if phase == 2:
        solver.advance(i, False, 15)
        return Command(close_at, rot, hand.thumb_in, SLOW)
    if phase == 3:
        solver.advance(i, False, 25)
        return Command(close_at, rot, hand.closed, SLOW)
    return None


_KUKA_POWER = _KukaHand(_KUKA_OPEN, _KUKA_THUMB_IN, _KUKA_CLOSED)


class KukaPickSolver(PickSolver):
    """Palm down (fingers away from the robot, pitched 0.7 rad down) above the object, descend
    until it sits in front of the palm, turn the thumb in, close all fingers around it (a power
    grasp), lift / carry, hold."""

    point = "palm"

    def command(self, i: int) -> Command:
        obj = self.env.task.object_pos(self.env.readings)[i]
        p = self.env.readings.points[self.point][i]
        grasp = obj + _KUKA_DOWN @ (_KUKA_PALM_SITE - _KUKA_GRASP_CENTRE)
        phase = self.phase[i]
        if phase == 2:  # the thumb swings in: the hand stays where it was then
            self.hold[i] = grasp
        elif phase == 3:
            self.grasped[i] = obj
        cmd = _kuka_grasp(self, i, grasp, self.hold[i], _KUKA_DOWN, _KUKA_POWER, self.hover)
        if cmd is not None:
            return cmd
        if phase == 4:
            self.carry(i, obj, p)
        return Command(self.hold[i], _KUKA_DOWN, _KUKA_CLOSED, SLOW, rot_weight=0.05)


class KukaMoveSolver(_ToGoal, KukaPickSolver):
    pass


_KUKA_HOOK = _palm_down(0.0)  # palm down, fingers level, toward the cabinet
_KUKA_HOOK_OPEN = np.array([-0.47, 1.2, 0.3, 0.3] + [0.0, 1.2, 0.3, 0.3] * 2 + [0.263, 0, 0, 0])
"""Fingers pre-curled to hang down behind the handle; the index turned toward the thumb side."""
_KUKA_HOOK_HAND = _KukaHand(
    _KUKA_HOOK_OPEN,
    np.concatenate([_KUKA_HOOK_OPEN[:12], [1.396, 0, 0, 0]]),  # thumb in
    np.array([-0.47, 1.6, 1.4, 1.4] + [0.0, 1.6, 1.4, 1.4] * 2 + [1.396, 0.7, 0.7, 0.7]),
)
_KUKA_HANDLE_IN_PALM = np.array([0.075, 0.01, 0.02])
"""Where the handle centre is placed in the palm frame before closing: under the palm, the
knuckles just past it, so that the curled fingers hook behind it and the thumb comes under its
front, both within the success distance (4 cm) of its centre."""


class KukaCabinetSolver(Solver):
    """Palm down above the handle, fingers curled; descend so that they hang behind it, turn
    the thumb in under it, close (a hook grasp), pull the drawer open, hold."""

    point = "palm"

    def __init__(self, env: PixMCEnv):
        super().__init__(env)
        self.hold = np.zeros((env.num_envs, 3))

    def command(self, i: int) -> Command:
        r = self.env.readings
        h = self.env.task.handle(r)[i]
        grasp = h + _KUKA_HOOK @ (_KUKA_PALM_SITE - _KUKA_HANDLE_IN_PALM)
        closed = _KUKA_HOOK_HAND.closed
        cmd = _kuka_grasp(self, i, grasp, grasp, _KUKA_HOOK, _KUKA_HOOK_HAND, 0.08)
        if cmd is not None:
            return cmd
        if self.phase[i] == 4:  # pull until nearly fully open, then hold still
            self.hold[i] = grasp + (0.1, 0, 0)
            self.advance(i, bool(self.env.task.opening(r)[i] >= 0.38), 300)
            return Command(self.hold[i], _KUKA_HOOK, closed, PULL)
        if self.phase_step[i] == 0:
            self.hold[i] = r.points[self.point][i]
        return Command(self.hold[i], _KUKA_HOOK, closed, PULL)


HOOK_DEPTH = 0.02
"""How far past the handle centre the Franka finger pads go before closing: the handle then sits
between the fingers' middles and the closed pads hook behind it."""


class CabinetSolver(Solver):
    """Approach the handle from the robot's side, fingers above and below it, close, pull."""

    def __init__(self, env: PixMCEnv):
        super().__init__(env)
        self.hold = np.zeros((env.num_envs, 3))

    def command(self, i: int) -> Command:
        h = self.env.task.handle(self.env.readings)[i]
        front = _FRONT_Z
        phase = self.phase[i]
        if phase == 0:
            goal = h + (0.1, 0, 0)
            self.advance(i, self.near(i, goal, 0.01), 150)
            return Command(goal, front, OPEN)
        if phase == 1:
            goal = h + (-HOOK_DEPTH, 0, 0)
            self.advance(i, self.near(i, goal, 0.005), 60)
            return Command(goal, front, OPEN, SLOW)
        if phase == 2:
            self.advance(i, False, CLOSE_STEPS)
            return Command(h + (-HOOK_DEPTH, 0, 0), front, CLOSE, SLOW)
        hold = self.hold
        if phase == 3:  # pull until nearly fully open, then hold still
            hold[i] = h + (0.1 - HOOK_DEPTH, 0, 0)
            self.advance(i, bool(self.env.task.opening(self.env.readings)[i] >= 0.38), 300)
            return Command(hold[i], front, CLOSE, PULL)
        if self.phase_step[i] == 0:
            hold[i] = self.env.readings.points[self.point][i]
        return Command(hold[i], front, CLOSE, PULL)


SOLVERS: list[tuple[type, str, Callable[[PixMCEnv], Solver]]] = []
"""(task class, robot name, solver class): `make_solver` takes the first entry whose task class
the env's task is an instance of, for the env's robot; `register_solver` adds one (checked
first, so a subclass's solver wins over its base's)."""


def register_solver(task_class: type, robot: str, solver: Callable[[PixMCEnv], Solver]) -> None:
    """The scripted solver of a task of your own (`mvp.envs.tasks.register_task`) for `robot`
    ("franka", "kuka")."""
    SOLVERS.insert(0, (task_class, robot, solver))


def make_solver(env: PixMCEnv) -> Solver:
    """The scripted solver for the env's task (all eight tasks; a task registered later has
    one only where `register_solver` gave it one)."""
    for task_class, robot, solver in SOLVERS:
        if robot == env.robot.name and isinstance(env.task, task_class):
            return solver(env)
    raise NotImplementedError(
        f"no scripted solver for task {env.task.name!r}: scripted solvers exist for the eight "
        "PixMC tasks (Reach, Cabinet, Pick, Move for the Franka and the Kuka) and for tasks "
        "given one by mvp.envs.scripted.register_solver"
    )


def _register_the_eight() -> None:
    # Move before Pick: a Move is a Pick.
    for task_class, franka, kuka in (
        (Reach, ReachSolver, ReachSolver),
        (Move, MoveSolver, KukaMoveSolver),
        (Pick, PickSolver, KukaPickSolver),
        (Cabinet, CabinetSolver, KukaCabinetSolver),
    ):
        SOLVERS.append((task_class, "franka", franka))
        SOLVERS.append((task_class, "kuka", kuka))


_register_the_eight()
