"""The batched PixMC environment: one object steps N MuJoCo envs at once.

    env = PixMCEnv("FrankaReach", num_envs=64, obs=("pixels", "proprio", "state"), image_size=64)
    obs = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(actions)   # actions (N, A) in [-1, 1]

Each env owns an `MjData`; all share one `MjModel`. A step writes the control of every env, then
worker threads advance their slices of envs (MuJoCo releases the GIL), and the rewards, success and
resets are computed for all envs at once with numpy. Envs whose episode ended reset inside the same
step (Gymnasium's same-step autoreset); the observation that ended the episode is in
`info["final_obs"]`, so that PPO can bootstrap on time-outs.

Physics runs at 240 Hz with 4 substeps per 60 Hz action. A substep is `mj_step2` then `mj_step1`,
so that after the last substep the positions, velocities and their sensors describe the new state.
Contact forces (the arm touch sensors) come from the constraint solve of the last substep, i.e.
they lag the returned positions by one substep (1/240 s); a fresh solve would cost a quarter more
physics time per step.

Actions are the spec's delta joint-position targets, accumulated on the previous target and
clipped to the joint limits. The policy does not observe its targets, and the Menagerie servos
are force-limited: a hand pressed against the table stalls the arm while its targets run on, up
to the joint limits (a trained FrankaMove policy's largest arm lead had a median of 2.2 rad over
its episodes under version 0, docs/notes/oracle-v0.md), and reversing then takes many steps that
move nothing. So version 1 bounds each arm joint's target to within the task's
`arm_target_bound` (0.3 rad) of the joint as measured before the step; in free motion at full
action a target leads its joint by about 0.6 rad unbounded. The gripper and hand are never
bounded (their lead over a grasped object is the grip force).
"""

from __future__ import annotations

import copy
import os
import time
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
import torch

from mvp._batch_render import BatchRenderer, UnsupportedScene
from mvp._frustum import FrustumCuller
from mvp.envs.assets import compile_spec
from mvp.envs.render import (
    RenderBackendError,
    WorkerPool,
    gl_info,
    make_renderer,
    note_gl_info,
    render_workers,
)
from mvp.envs.scene import SensorLayout, build_scene
from mvp.envs.tasks import Readings, Task, make_task
from mvp.envs.tasks.base import ACTION_PENALTY

OBS_KEYS = ("pixels", "proprio", "state")
POLICY_DT = 1.0 / 60.0
ACTION_SCALE = 7.5
"""With dt = 1/60, at most 0.125 rad per step for a joint with speed_scale 1."""
RESET_NOISE = 0.125
"""Joint reset noise: U(-RESET_NOISE, RESET_NOISE) added to the default pose."""
OBS_CLIP = 5.0
SUCCESS_STEPS = 10
"""The task condition must hold this many consecutive steps; success then latches."""
ONCE = "once"
"""The criterion every env reports beside the task's own: the task's success condition at any
single step, latched (no 10-step window). The original PixMC code's FrankaMove counted success
this way; see docs/tasks.md."""
ARM_CONTACT_FORCE = 1.0
"""Newtons of normal contact force on any arm link that end the episode."""


class Latch:
    """Per-env condition that must hold `steps` consecutive steps, then stays reached until its
    env resets: the spec's success and each task criterion (SUCCESS_STEPS), `once` (1)."""

    def __init__(self, num_envs: int, steps: int = SUCCESS_STEPS):
        self.steps = steps
        self.count = np.zeros(num_envs, dtype=np.int64)
        self.reached = np.zeros(num_envs, dtype=bool)

    def update(self, cond: np.ndarray) -> None:
        self.count = np.where(cond, self.count + 1, 0)
        self.reached |= self.count >= self.steps

    def reset(self, ids: np.ndarray) -> None:
        self.count[ids] = 0
        self.reached[ids] = False

    def set(self, count: np.ndarray, reached: np.ndarray) -> None:
        if count.shape != self.count.shape or reached.shape != self.reached.shape:
            raise ValueError(
                f"latch state of shapes {count.shape}, {reached.shape} does not fit "
                f"{len(self.count)} envs"
            )
        self.count = count.astype(np.int64)
        self.reached = reached.astype(bool)


IMAGE_SIZE = 64
"""The wrist frame's side in pixels, the benchmark's at CPU scale (the paper's is 224: pass
`image_size=224`). Every command's `--image-size` defaults to it."""


RENDERERS = ("mujoco", "batch", "auto")
"""How wrist frames can be drawn (`PixMCEnv(renderer=...)`, `--renderer`): "auto" is "batch"
where it can draw the scene (EGL, the render processes, a scene it reproduces), else "mujoco";
`PixMCEnv.renderer_used` says which, once a frame is drawn."""


class PixMCEnv:
    """N envs of one PixMC task, stepped together; observations are torch tensors on `device`.

    Args:
        task: a registered task name (see `mvp tasks`) or a Task object.
        num_envs: number of envs stepped together.
        obs: observation keys to return, a subset of ("pixels", "proprio", "state"). Pixels are
            rendered only when asked for.
        image_size: side of the square wrist-camera image (IMAGE_SIZE, 64, by default).
        device: torch device of the returned tensors.
        seed: seed of the reset randomisation (`reset(seed=...)` reseeds).
        visual: "fast" (decimated meshes, no shadows) or "full" (original meshes, shadows).
        num_workers: threads that step and render env slices; default: the usable cores.
        arm_contact_force: arm-link contact force (N) that terminates an episode.
        cull: before each wrist frame is drawn, hide the geoms outside the camera's view
            (mvp._frustum): the same pixels, fewer draws; False draws everything (to measure
            what it saves).
        renderer: how wrist frames are drawn: "mujoco" (MuJoCo's renderer, one frame at a
            time) or "batch" (mvp._batch_render: every env of a render process in one pass,
            the same pixels as MuJoCo's but for rare edge pixels; docs/benchmarks.md). "batch"
            needs an EGL OpenGL (MUJOCO_GL=egl) and the render processes; "auto" takes it
            where it can, else "mujoco" (`renderer_used` says which).

    The task's rules (its version and options: `make_task`) include the arm-target bound.
    """

    def __init__(
        self,
        task: str | Task,
        num_envs: int = 16,
        obs: Sequence[str] = ("proprio", "state"),
        image_size: int = IMAGE_SIZE,
        device: str | torch.device = "cpu",
        seed: int = 0,
        visual: str = "fast",
        num_workers: int | None = None,
        arm_contact_force: float = ARM_CONTACT_FORCE,
        cull: bool = True,
        renderer: str = "mujoco",
    ):
        for name, value in (("num_envs", num_envs), ("image_size", image_size), ("seed", seed)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TypeError(f"{name} must be an integer, got {value!r}")
        if num_workers is not None and (
            isinstance(num_workers, bool) or not isinstance(num_workers, (int, np.integer))
        ):
            raise TypeError(f"num_workers must be an integer or None, got {num_workers!r}")
        self.task = make_task(task) if isinstance(task, str) else task
        self.cull = cull
        if renderer not in RENDERERS:
            raise ValueError(f"unknown renderer {renderer!r}; choose one of {', '.join(RENDERERS)}")
        self.renderer = renderer
        self.renderer_used: str | None = None
        """The renderer that drew the wrist frames ("mujoco" or "batch"); None before one was
        drawn, or with renderer="auto" until then."""
        self.renderer_note = ""
        """With renderer="auto" and "mujoco" chosen: why not "batch"."""
        if isinstance(obs, str) or not obs:
            raise ValueError(
                f"obs must be a sequence of observation keys, one or more of {', '.join(OBS_KEYS)};"
                f" got {obs!r}"
            )
        unknown = [k for k in obs if k not in OBS_KEYS]
        if unknown:
            raise ValueError(
                f"unknown observation keys {unknown}; choose from {', '.join(OBS_KEYS)}"
            )
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        if "pixels" in obs and image_size < 8:  # (a state-only env renders nothing)
            raise ValueError(f"image_size must be at least 8 pixels, got {image_size}")
        self.obs_keys = tuple(k for k in OBS_KEYS if k in obs)
        self.num_envs = num_envs
        self.image_size = image_size
        self.device = torch.device(device)
        self.arm_contact_force = arm_contact_force
        robot = self.robot = self.task.robot
        if ONCE in self.task.criteria_names:
            raise ValueError(f"task criterion name {ONCE!r} is taken by the env's own criterion")

        spec = build_scene(robot, visual, table=self.task.table)
        self.task.build(spec)
        self.model = model = compile_spec(spec)
        self.substeps = round(POLICY_DT / model.opt.timestep)
        self.layout = SensorLayout.from_model(model, robot)

        jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot.joints]
        self._qpos_adr = model.jnt_qposadr[jid]
        self._qvel_adr = model.jnt_dofadr[jid]
        self.joint_lower, self.joint_upper = model.jnt_range[jid].T.copy()
        default_q = np.array(robot.default_q)
        pose = self.task.start_arm_pose
        if pose is not None:  # the task's own start pose of the arm
            default_q[: len(pose)] = pose
        self.default_q = np.clip(default_q, self.joint_lower, self.joint_upper)
        col = {j: k for k, j in enumerate(robot.joints)}
        self._action_joint = np.array([col[a.joints[0]] for a in robot.actions])
        # Coupled joints (the Franka fingers) share the reset noise of their action's first joint.
        self._noise_source = np.arange(robot.dof)
        for a in robot.actions:
            for j in a.joints[1:]:
                self._noise_source[col[j]] = col[a.joints[0]]
        self._actuator_id = np.array(
            [
                mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a.actuator)
                for a in robot.actions
            ]
        )
        self.target_lower = self.joint_lower[self._action_joint]
        self.target_upper = self.joint_upper[self._action_joint]
        self._target_step = (
            np.array([a.speed_scale for a in robot.actions]) * POLICY_DT * ACTION_SCALE
        )
        self._ctrl_scale = np.array([a.ctrl_scale for a in robot.actions])

        self.datas = [mujoco.MjData(model) for _ in range(num_envs)]
        self.task.bind(model, num_envs)
        workers = num_workers or min(len(os.sched_getaffinity(0)), num_envs)
        self._pool = WorkerPool(workers)
        self._closed = False
        self._chunks = [c for c in np.array_split(np.arange(num_envs), workers) if len(c)]

        self._sensors = np.zeros((num_envs, model.nsensordata))
        self._ctrl = np.zeros((num_envs, model.nu))
        self.targets = np.zeros((num_envs, robot.action_dim))
        self.episode_step = np.zeros(num_envs, dtype=np.int64)
        self.episode_return = np.zeros(num_envs)
        self._success = Latch(num_envs)
        self._criteria = {k: Latch(num_envs) for k in self.task.criteria_names}
        self._criteria[ONCE] = Latch(num_envs, steps=1)
        self._pixels = np.zeros((num_envs, image_size, image_size, 3), dtype=np.uint8)
        self._rng = np.random.default_rng(seed)
        # The first reset() after construction replays the construction-time reset, so that
        # `PixMCEnv(seed=s).reset()` equals `env.reset(seed=s)`.
        self._initial_seed: int | None = seed
        self._main_renderers: dict[tuple[int, int], Any] = {}
        self._render_procs: Any = None  # made at the first wrist frame (render_workers())
        self.time_parts: dict[str, float] = {"physics": 0.0, "render": 0.0}
        """Seconds spent so far in the physics workers and in rendering wrist frames (a
        caller reads and resets them to split its own time: `mvp bench train`)."""
        self.readings = self._reset_envs(np.arange(num_envs))

    # -- spaces --------------------------------------------------------------------------------
    @property
    def action_dim(self) -> int:
        return self.robot.action_dim

    @property
    def proprio_dim(self) -> int:
        return 2 * self.robot.dof

    @property
    def state_dim(self) -> int:
        return self.proprio_dim + self.task.feature_dim

    @property
    def success(self) -> np.ndarray:
        """(N,) bool: the task condition has held SUCCESS_STEPS steps this episode."""
        return self._success.reached

    @property
    def criteria_names(self) -> tuple[str, ...]:
        """The task's criteria, then `once`."""
        return tuple(self._criteria)

    @property
    def criteria(self) -> dict[str, np.ndarray]:
        """name -> (N,) bool for each of `criteria_names`: the task's, latched like `success`,
        and `once`, the success condition at any one step."""
        return {k: v.reached for k, v in self._criteria.items()}

    @property
    def target_q(self) -> np.ndarray:
        """(num_envs, action_dim): the measured position of the joint each action's target drives
        (for a coupled action, its first joint), in the same columns as `targets`."""
        return self.readings.q[:, self._action_joint]

    # -- the robot in the compiled model (for controllers that act through the action space,
    #    such as the scripted solvers) ----------------------------------------------------------
    @property
    def num_workers(self) -> int:
        """Worker threads that step and render the envs (each takes a contiguous chunk)."""
        return len(self._chunks)

    @property
    def qpos_addresses(self) -> np.ndarray:
        """(dof,) qpos address of each robot joint, in `robot.joints` order."""
        return self._qpos_adr.copy()

    @property
    def qvel_addresses(self) -> np.ndarray:
        """(dof,) qvel (dof) address of each robot joint, in `robot.joints` order."""
        return self._qvel_adr.copy()

    @property
    def action_joints(self) -> np.ndarray:
        """(action_dim,) index into `robot.joints` of the joint each action's target drives
        (for a coupled action, its first joint); the first `robot.arm_actions` are the arm's."""
        return self._action_joint.copy()

    @property
    def actuator_ids(self) -> np.ndarray:
        """(action_dim,) MuJoCo actuator id of each action dimension."""
        return self._actuator_id.copy()

    @property
    def target_step(self) -> np.ndarray:
        """(action_dim,) change of each target per step at action 1 (radians, or the actuator's
        unit): targets += target_step * a, before the bounds."""
        return self._target_step.copy()

    @property
    def episode_length(self) -> int:
        return self.task.episode_length

    @property
    def obs_shapes(self) -> dict[str, tuple[int, ...]]:
        shapes = {
            "pixels": (3, self.image_size, self.image_size),
            "proprio": (self.proprio_dim,),
            "state": (self.state_dim,),
        }
        return {k: shapes[k] for k in self.obs_keys}

    # -- reset ---------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> dict[str, torch.Tensor]:
        """Reset every env; a seed restarts the reset randomisation."""
        seed = self._initial_seed if seed is None else seed
        self._initial_seed = None
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.readings = self._reset_envs(np.arange(self.num_envs))
        return self._observe(self.readings)

    def _reset_envs(self, ids: np.ndarray) -> Readings:
        m, n = self.model, len(ids)
        noise = self._rng.uniform(-RESET_NOISE, RESET_NOISE, (n, self.robot.dof))[
            :, self._noise_source
        ]
        q = np.clip(self.default_q + noise, self.joint_lower, self.joint_upper)
        for k, i in enumerate(ids):
            d = self.datas[i]
            mujoco.mj_resetData(m, d)
            d.qpos[self._qpos_adr] = q[k]
        self.targets[ids] = q[:, self._action_joint]
        self.task.reset(ids, self._rng, self.datas)
        self._write_ctrl(ids)
        for i in ids:
            d = self.datas[i]
            d.ctrl[:] = self._ctrl[i]
            mujoco.mj_forward(m, d)
            self._sensors[i] = d.sensordata
        self.episode_step[ids] = 0
        self.episode_return[ids] = 0.0
        for latch in (self._success, *self._criteria.values()):
            latch.reset(ids)
        return self._read()

    def _write_ctrl(self, ids: np.ndarray | slice) -> None:
        self._ctrl[ids[:, None] if isinstance(ids, np.ndarray) else ids, self._actuator_id] = (
            self.targets[ids] * self._ctrl_scale
        )

    # -- step ----------------------------------------------------------------------------------
    def step(
        self, actions: torch.Tensor | np.ndarray
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """Advance every env by one 60 Hz step; see the module docstring for the contract."""
        a = self._check_actions(actions)
        self._initial_seed = None
        targets = self.targets + self._target_step * a
        if self.task.arm_target_bound is not None:
            k, lead = self.robot.arm_actions, self.task.arm_target_bound
            q = self.target_q[:, :k]
            targets[:, :k] = np.clip(targets[:, :k], q - lead, q + lead)
        self.targets = np.clip(targets, self.target_lower, self.target_upper)
        self._write_ctrl(slice(None))
        t0 = time.perf_counter()
        self._pool.run(self._physics, self._chunks)
        self.time_parts["physics"] += time.perf_counter() - t0
        r = self._read()

        raw = self.task.raw_terms(r)
        terms = self.task.reward_terms(r, raw)
        terms["action_penalty"] = -ACTION_PENALTY * np.sum(a * a, axis=-1)
        reward = sum(terms.values())
        cond = self.task.success(r)
        self._success.update(cond)
        self._criteria[ONCE].update(cond)
        for k, c in self.task.criteria(r).items():
            self._criteria[k].update(c)
        self.episode_step += 1
        self.episode_return += reward
        arm_contact = (r.touch > self.arm_contact_force).any(axis=-1)
        terminated = arm_contact | self.task.terminated(r)
        truncated = (self.episode_step >= self.episode_length) & ~terminated
        done = terminated | truncated

        obs = self._observe(r)
        info: dict[str, Any] = {
            "success": self._tensor(self.success.astype(np.float32)),
            "criteria": {k: self._tensor(v.astype(np.float32)) for k, v in self.criteria.items()},
            "reward_terms": {k: self._tensor(v.astype(np.float32)) for k, v in terms.items()},
            "raw_terms": {k: self._tensor(np.asarray(v, np.float32)) for k, v in raw.items()},
            "arm_contact": self._tensor(arm_contact),
            "episode_return": self._tensor(self.episode_return.astype(np.float32)),
            "episode_length": self._tensor(self.episode_step.copy()),
            "done": self._tensor(done),
            "final_obs": obs,
        }
        ids = np.flatnonzero(done)
        if len(ids):
            self.readings = self._reset_envs(ids)
            info["final_obs"] = obs
            obs = self._observe(self.readings, reset_ids=ids)
        else:
            self.readings = r
        return (
            obs,
            self._tensor(reward.astype(np.float32)),
            self._tensor(terminated),
            self._tensor(truncated),
            info,
        )

    # -- state (checkpoints) ---------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue exactly from here: physics, targets, counters, RNG."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        physics = np.zeros((self.num_envs, mujoco.mj_stateSize(self.model, spec)))
        for i, d in enumerate(self.datas):
            mujoco.mj_getState(self.model, d, physics[i], spec)
        return {
            "physics": physics,
            "targets": self.targets.copy(),
            "episode_step": self.episode_step.copy(),
            "episode_return": self.episode_return.copy(),
            "success_count": self._success.count.copy(),
            "success": self._success.reached.copy(),
            "criteria_count": {k: v.count.copy() for k, v in self._criteria.items()},
            "criteria": {k: v.reached.copy() for k, v in self._criteria.items()},
            "rng": self._rng.bit_generator.state,
            "task": {k: getattr(self.task, k).copy() for k in self.task.state_arrays},
        }

    def set_state(self, state: dict[str, Any]) -> dict[str, torch.Tensor]:
        """Restore `get_state()` output (same task and num_envs); returns the observation."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        physics = np.asarray(state["physics"])
        if physics.shape != (self.num_envs, mujoco.mj_stateSize(self.model, spec)):
            raise ValueError(
                f"env state of shape {physics.shape} does not fit {self.num_envs} envs of "
                f"{self.task.name}"
            )
        for i, d in enumerate(self.datas):
            mujoco.mj_setState(self.model, d, physics[i], spec)
            mujoco.mj_forward(self.model, d)
            self._sensors[i] = d.sensordata
        self.targets = np.array(state["targets"], dtype=np.float64)
        self._write_ctrl(slice(None))
        self.episode_step = np.array(state["episode_step"])
        self.episode_return = np.array(state["episode_return"])
        self._success.set(np.asarray(state["success_count"]), np.asarray(state["success"]))
        # Env states saved before the criteria existed restart them from zero.
        zeros = np.zeros(self.num_envs, np.int64)
        for k, latch in self._criteria.items():
            latch.set(
                np.asarray(state.get("criteria_count", {}).get(k, zeros)),
                np.asarray(state.get("criteria", {}).get(k, zeros)),
            )
        self._rng.bit_generator.state = state["rng"]
        for k, v in state["task"].items():
            getattr(self.task, k)[:] = v
        self._initial_seed = None
        self.readings = self._read()
        return self._observe(self.readings)

    def _check_actions(self, actions: torch.Tensor | np.ndarray) -> np.ndarray:
        if self._closed:
            raise RuntimeError("step() on a closed env")
        if isinstance(actions, torch.Tensor):
            if actions.is_complex():
                raise ValueError("actions must be real numbers, got a complex tensor")
            # Through float64 on the CPU: numpy has no bf16 (or other torch-only dtypes).
            actions = actions.detach().to("cpu", torch.float64).numpy()
        elif np.iscomplexobj(actions):
            raise ValueError("actions must be real numbers, got a complex array")
        else:
            # Only numbers: numpy would also turn numeric strings, bytes, dates and durations
            # into floats.
            kind = np.asarray(actions).dtype.kind
            if kind not in "biuf":
                raise ValueError(
                    f"actions must be an array of numbers, got dtype {np.asarray(actions).dtype}"
                )
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"actions must be an array of numbers: {err}") from None
        if a.shape != (self.num_envs, self.action_dim):
            raise ValueError(
                "actions must have shape (num_envs, action_dim) = "
                f"{(self.num_envs, self.action_dim)}, "
                f"got {a.shape}"
            )
        bad = ~np.isfinite(a).all(axis=-1)
        if bad.any():
            raise ValueError(
                f"actions are NaN or infinite in envs {np.flatnonzero(bad).tolist()[:10]}; "
                "nothing was stepped and the env state is unchanged"
            )
        return np.clip(a, -1.0, 1.0)

    def _physics(self, _: dict, ids: np.ndarray) -> None:
        m, n = self.model, self.substeps
        for i in ids:
            d = self.datas[i]
            d.ctrl[:] = self._ctrl[i]
            mujoco.mj_step2(m, d)
            if n > 1:
                mujoco.mj_step(m, d, n - 1)
            mujoco.mj_step1(m, d)
            self._sensors[i] = d.sensordata

    # -- observations --------------------------------------------------------------------------
    def _read(self) -> Readings:
        s, lay = self._sensors, self.layout
        points = {k: s[:, idx] for k, idx in lay.points.items()}
        if "lf" in points and "rf" in points:
            points["hand"] = 0.5 * (points["lf"] + points["rf"])
        return Readings(
            q=s[:, lay.q],
            qd=s[:, lay.qd],
            points=points,
            touch=s[:, lay.touch],
            extra={k: s[:, idx] for k, idx in lay.extra.items()},
        )

    def proprio(self, r: Readings) -> np.ndarray:
        """(N, 2 dof): joint positions scaled to [-1, 1] by their limits, then 0.1 * velocities."""
        scaled = 2.0 * (r.q - self.joint_lower) / (self.joint_upper - self.joint_lower) - 1.0
        return np.clip(np.concatenate([scaled, 0.1 * r.qd], axis=-1), -OBS_CLIP, OBS_CLIP)

    def state(self, r: Readings) -> np.ndarray:
        """(N, state_dim): proprio followed by the task's oracle features."""
        return np.clip(
            np.concatenate([self.proprio(r), self.task.features(r)], axis=-1), -OBS_CLIP, OBS_CLIP
        )

    def _observe(self, r: Readings, reset_ids: np.ndarray | None = None) -> dict[str, torch.Tensor]:
        obs = {}
        if "proprio" in self.obs_keys:
            obs["proprio"] = self._tensor(self.proprio(r).astype(np.float32))
        if "state" in self.obs_keys:
            obs["state"] = self._tensor(self.state(r).astype(np.float32))
        if "pixels" in self.obs_keys:
            if reset_ids is not None:
                # Only the reset envs changed; `final` holds its own copy of the previous frames.
                self._render_wrist(
                    [c for c in np.array_split(reset_ids, len(self._chunks)) if len(c)]
                )
            else:
                self._render_wrist(self._chunks)
            obs["pixels"] = self._tensor(self._pixels).permute(0, 3, 1, 2).contiguous()
        return obs

    @property
    def gl_renderer(self) -> str | None:
        """The OpenGL renderer the frames come from (e.g. "llvmpipe (LLVM 15.0.6, 256 bits)" on
        a CPU, the GPU's name with NVIDIA's EGL); None before anything was rendered."""
        return gl_info().get("renderer")

    def render_wrist(self) -> np.ndarray:
        """(N, H, W, 3) uint8: every env's wrist-camera frame now, at `image_size`, rendered on
        the render workers as the pixel observation is (for an env made without `pixels`)."""
        self._render_wrist(self._chunks)
        return self._pixels.copy()

    def _render_wrist(self, chunks: Sequence[np.ndarray]) -> None:
        """The wrist frames of the envs in `chunks` into `_pixels`, chunk k on render worker k:
        a process each (mvp.envs.render_proc: no Mesa race between threads' contexts), or with
        MVP_RENDER_WORKERS=threads the env's worker threads."""
        t0 = time.perf_counter()
        try:
            self._render_chunks(chunks)
        finally:
            self.time_parts["render"] += time.perf_counter() - t0

    def _render_chunks(self, chunks: Sequence[np.ndarray]) -> None:
        if self.renderer_used is None:
            self.renderer_used = self._choose_renderer()
        if render_workers() == "threads":
            if self.renderer_used == "batch":
                raise RenderBackendError(
                    "renderer='batch' draws in render processes; unset MVP_RENDER_WORKERS=threads "
                    "or use renderer='mujoco'"
                )
            self._pool.run(self._render, chunks)
            return
        if self._render_procs is None:
            # the render processes only when pixels are first rendered
            from mvp.envs.render_proc import RenderProcesses

            size, k = self.image_size, len(self._chunks)

            def start(renderer: str) -> RenderProcesses:
                return RenderProcesses(
                    self.model,
                    self.num_envs,
                    size,
                    size,
                    "wrist",
                    k,
                    cull=self.cull,
                    renderer=renderer,
                )

            try:
                procs = start(self.renderer_used)
            except RenderBackendError as err:
                if self.renderer != "auto" or self.renderer_used != "batch":
                    raise
                # auto: MuJoCo's renderer where the batched one cannot start (no EGL context,
                # a framebuffer too large for the envs of one process...)
                self.renderer_used = "mujoco"
                self.renderer_note = f"the batched renderer could not start: {err}"
                procs = start("mujoco")
            procs.frames[:] = self._pixels
            self._render_procs, self._pixels = procs, procs.frames
            note_gl_info(procs.gl_info)
        self._render_procs.render(self.datas, chunks)

    def _choose_renderer(self) -> str:
        """The renderer to draw with: `renderer`, or for "auto" "batch" where it can draw this
        env's frames (else "mujoco", and `renderer_note` says why)."""
        if self.renderer != "auto":
            return self.renderer
        why = ""
        if render_workers() == "threads":
            why = "MVP_RENDER_WORKERS=threads"
        elif os.environ.get("MUJOCO_GL", "").lower() != "egl":
            why = f"MUJOCO_GL={os.environ.get('MUJOCO_GL')} (the batched renderer needs egl)"
        else:
            try:
                import moderngl  # noqa: F401  (optional at run time: the batched renderer's GL)

                size = self.image_size
                BatchRenderer.check(self.model, "wrist", size, size)
            except ImportError as err:
                why = f"moderngl is not importable ({err})"
            except UnsupportedScene as err:
                why = str(err)
        self.renderer_note = why
        return "mujoco" if why else "batch"

    def _render(self, local: dict, ids: np.ndarray) -> None:
        renderer = local.get("wrist")
        if renderer is None:
            # A model of this thread's own: culling hides geoms by changing its geom groups.
            model = copy.copy(self.model) if self.cull else self.model
            renderer = local["wrist"] = make_renderer(model, self.image_size, self.image_size)
            local["cull"] = (
                FrustumCuller(model, "wrist", self.image_size, self.image_size)
                if self.cull
                else None
            )
        culler = local["cull"]
        for i in ids:
            if culler is not None:
                culler.cull(self.datas[i])
            renderer.update_scene(self.datas[i], camera="wrist")
            renderer.render(out=self._pixels[i])

    def _tensor(self, x: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(x)).to(self.device)

    def render_camera(
        self, env_id: int = 0, camera: str = "third", size: tuple[int, int] = (480, 640)
    ) -> np.ndarray:
        """(H, W, 3) uint8 frame of one env from a named camera ("wrist" or "third")."""
        renderer = self._main_renderers.get(size)
        if renderer is None:
            renderer = self._main_renderers[size] = make_renderer(self.model, *size)
        renderer.update_scene(self.datas[env_id], camera=camera)
        return renderer.render()

    def in_wrist_view(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: each env's world point (N, 3) projects inside its wrist-camera image, in
        front of the camera (a projection test: a point hidden behind the hand still counts)."""
        cam = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "wrist")
        half = np.tan(np.deg2rad(self.model.cam_fovy[cam]) / 2)  # square image
        pos = np.stack([d.cam_xpos[cam] for d in self.datas])  # (N, 3)
        rot = np.stack([d.cam_xmat[cam].reshape(3, 3) for d in self.datas])  # columns: x, y, z
        v = np.einsum("nji,nj->ni", rot, np.asarray(points) - pos)  # camera frame (N, 3)
        depth = -v[:, 2]  # the camera looks along its -z
        with np.errstate(divide="ignore", invalid="ignore"):
            inside = (np.abs(v[:, 0] / depth) <= half) & (np.abs(v[:, 1] / depth) <= half)
        return (depth > 0) & inside

    def points_in_view(self) -> dict[str, np.ndarray]:
        """name -> (N,) bool: each of the task's points of interest (`Task.points_of_interest`:
        Reach's goal, Cabinet's handle, the Pick object, the Move object and goal) in each env's
        wrist image now (`in_wrist_view`). After `step`, an env that ended is at its new reset."""
        return {
            k: self.in_wrist_view(p) for k, p in self.task.points_of_interest(self.readings).items()
        }

    def close(self, wait: bool = True) -> None:
        """Stop the worker threads and release the renderers."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        self._pool.close(wait)
        if self._render_procs is not None:
            self._pixels = self._pixels.copy()  # off the shared mapping, which closes now
            self._render_procs.close()
            self._render_procs = None
        for r in self._main_renderers.values():
            r.close()

    def __enter__(self) -> PixMCEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        # Never join threads from a finaliser: at interpreter exit they can no longer run.
        if not getattr(self, "_closed", True):
            self.close(wait=False)


def make(task: str, num_envs: int = 16, **kwargs: Any) -> PixMCEnv:
    """`PixMCEnv(task, num_envs, **kwargs)`."""
    return PixMCEnv(task, num_envs, **kwargs)
