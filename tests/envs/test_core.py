"""The batched env contract, for every registered task: spaces, resets, control, episode ends,
determinism and input checking (task contract: docs/tasks.md, "Common to all tasks")."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import mujoco
import numpy as np
import pytest
import torch

from mvp.envs import OBS_KEYS, TASKS, PixMCEnv, UnknownTaskError, make_task
from mvp.envs.tasks.base import ARM_TARGET_BOUND

ALL_TASKS = list(TASKS)
TABLE_TASKS = [name for name in TASKS if make_task(name).table]
INFO_KEYS = {"success", "reward_terms", "final_obs", "arm_contact", "episode_return"}
INFO_KEYS |= {"episode_length", "done"}
DT, ACTION_SCALE, RESET_NOISE, PENALTY = 1.0 / 60.0, 7.5, 0.125, 0.01


def joint_limits(env: PixMCEnv) -> tuple[np.ndarray, np.ndarray]:
    """(dof,) lower and upper limits of the robot joints, looked up by name in the model."""
    ids = [mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in env.robot.joints]
    return env.model.jnt_range[ids, 0], env.model.jnt_range[ids, 1]


def joint_state(env: PixMCEnv) -> tuple[np.ndarray, np.ndarray]:
    """(N, dof) joint positions and velocities, read straight from MjData by joint name."""
    ids = [mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in env.robot.joints]
    qadr, vadr = env.model.jnt_qposadr[ids], env.model.jnt_dofadr[ids]
    return (
        np.stack([d.qpos[qadr] for d in env.datas]),
        np.stack([d.qvel[vadr] for d in env.datas]),
    )


def action_joint_cols(env: PixMCEnv) -> list[int]:
    """Column in `robot.joints` of the (first) joint each action dimension drives."""
    return [env.robot.joints.index(a.joints[0]) for a in env.robot.actions]


def expected_proprio(env: PixMCEnv) -> np.ndarray:
    q, qd = joint_state(env)
    lo, hi = joint_limits(env)
    return np.clip(np.concatenate([2 * (q - lo) / (hi - lo) - 1, 0.1 * qd], axis=-1), -5, 5)


def snapshot(env: PixMCEnv) -> dict[str, np.ndarray]:
    """Everything a step may change."""
    fields = ("qpos", "qvel", "act", "ctrl", "mocap_pos", "qacc_warmstart", "sensordata")
    snap = {f: np.stack([getattr(d, f).copy() for d in env.datas]) for f in fields}
    snap["time"] = np.array([d.time for d in env.datas])
    snap["targets"] = env.targets.copy()
    snap["episode_step"] = env.episode_step.copy()
    snap["episode_return"] = env.episode_return.copy()
    return snap


def assert_obs(env: PixMCEnv, obs: dict[str, torch.Tensor]) -> None:
    n = env.num_envs
    assert set(obs) == set(env.obs_keys) == set(env.obs_shapes)
    for key, value in obs.items():
        assert isinstance(value, torch.Tensor)
        assert tuple(value.shape) == (n, *env.obs_shapes[key]), key
    if "pixels" in obs:
        px = obs["pixels"]
        assert px.dtype == torch.uint8
        assert px.shape == (n, 3, env.image_size, env.image_size)
        assert px.float().std() > 1.0  # a real image, not a blank frame
    if "proprio" in obs:
        assert obs["proprio"].dtype == torch.float32
        assert obs["proprio"].shape == (n, 2 * env.robot.dof)
    if "state" in obs:
        assert obs["state"].dtype == torch.float32
        assert obs["state"].shape == (n, env.state_dim)
        assert env.state_dim == 2 * env.robot.dof + env.task.feature_dim
    for key in ("proprio", "state"):
        if key in obs:
            assert torch.isfinite(obs[key]).all()
            assert obs[key].abs().max() <= 5.0


def drive_into_table(env: PixMCEnv) -> np.ndarray:
    """Full-speed joint 2 and joint 4 (action indices 1, 3) swing the arm down onto the table."""
    a = np.zeros((env.num_envs, env.action_dim))
    a[:, [1, 3]] = 1.0
    return a


# -- spaces and one step ------------------------------------------------------------------------
@pytest.mark.parametrize("task", ALL_TASKS)
def test_reset_and_step_contract(shared_env, task: str) -> None:
    env = shared_env(task, num_envs=2, obs=OBS_KEYS, image_size=32)
    n = env.num_envs
    assert env.obs_keys == OBS_KEYS
    assert env.action_dim == len(env.robot.actions) and env.proprio_dim == 2 * env.robot.dof
    assert_obs(env, env.reset(seed=0))

    rng = np.random.default_rng(0)
    random = torch.from_numpy(rng.uniform(-1, 1, (n, env.action_dim)).astype(np.float32))
    for actions in (np.zeros((n, env.action_dim)), random):
        obs, reward, terminated, truncated, info = env.step(actions)
        assert_obs(env, obs)
        assert reward.shape == (n,) and reward.dtype == torch.float32
        assert torch.isfinite(reward).all()
        for flag in (terminated, truncated, info["done"], info["arm_contact"]):
            assert flag.shape == (n,) and flag.dtype == torch.bool
        # Nothing touches at the reset pose, and one step is far from the time limit.
        assert not terminated.any() and not truncated.any() and not info["done"].any()

        assert set(info) >= INFO_KEYS
        assert info["success"].shape == (n,)
        assert set(info["success"].tolist()) <= {0.0, 1.0}
        assert info["episode_length"].tolist() == env.episode_step.tolist()
        assert set(info["final_obs"]) == set(obs)
        for key, value in info["final_obs"].items():
            assert value.shape == obs[key].shape and value.dtype == obs[key].dtype

        terms = info["reward_terms"]
        assert "action_penalty" in terms and len(terms) >= 2
        for name, term in terms.items():
            assert term.shape == (n,), name
            assert torch.isfinite(term).all(), name
        total = torch.stack(list(terms.values())).sum(0)
        torch.testing.assert_close(total, reward, rtol=1e-5, atol=1e-5)
        a = np.asarray(actions, dtype=np.float64)
        np.testing.assert_allclose(
            terms["action_penalty"].numpy(), -PENALTY * (a * a).sum(-1), rtol=1e-5, atol=1e-7
        )


@pytest.mark.parametrize("task", ALL_TASKS)
def test_reset_follows_spec(shared_env, task: str) -> None:
    """q = clip(default + U(-0.125, 0.125)), qd = 0, target = q; proprio scaled by the limits."""
    env = shared_env(task, num_envs=2, obs=("proprio", "state"))
    lo, hi = joint_limits(env)
    # The task's start pose: the robot's default (Reach under v1: its lookout pose, whose own
    # test is in test_reach.py), clipped to the limits.
    pose = np.asarray(env.robot.default_q, dtype=float)
    if env.task.start_arm_pose is not None:
        pose[: env.robot.arm_actions] = env.task.start_arm_pose
    default = np.clip(pose, lo, hi)
    cols = action_joint_cols(env)
    seen = []
    for seed in range(3):
        obs = env.reset(seed=seed)
        q, qd = joint_state(env)
        assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)
        assert np.all(np.abs(q - default) <= RESET_NOISE + 1e-12)
        assert np.abs(q - default).max() > 1e-3  # the noise is there
        np.testing.assert_array_equal(qd, 0.0)
        np.testing.assert_allclose(env.targets, q[:, cols], atol=1e-12)
        for a in env.robot.actions:  # coupled joints (Franka fingers) open together
            for j in a.joints[1:]:
                col = env.robot.joints.index(j)
                np.testing.assert_allclose(q[:, col], q[:, env.robot.joints.index(a.joints[0])])
        np.testing.assert_allclose(obs["proprio"].numpy(), expected_proprio(env), atol=1e-6)
        np.testing.assert_array_equal(obs["state"][:, : env.proprio_dim], obs["proprio"])
        assert env.episode_step.tolist() == [0] * env.num_envs
        seen.append(q)
    assert not np.allclose(seen[0], seen[1])


@pytest.mark.parametrize("task", ALL_TASKS)
def test_proprio_tracks_joints_after_steps(shared_env, task: str) -> None:
    env = shared_env(task, num_envs=2, obs=("proprio", "state"))
    env.reset(seed=4)
    rng = np.random.default_rng(4)
    for _ in range(5):
        obs, *_ = env.step(rng.uniform(-1, 1, (env.num_envs, env.action_dim)))
    assert env.episode_step.tolist() == [5, 5]
    np.testing.assert_allclose(obs["proprio"].numpy(), expected_proprio(env), atol=1e-5)
    assert np.abs(obs["proprio"][:, env.robot.dof :].numpy()).max() > 0  # joints are moving
    np.testing.assert_array_equal(obs["state"][:, : env.proprio_dim], obs["proprio"])


# -- control ------------------------------------------------------------------------------------
@pytest.mark.parametrize("task", ALL_TASKS)
def test_delta_target_rule(shared_env, task: str) -> None:
    """target = clip(target + speed_scale * dt * 7.5 * clip(a, -1, 1), lower, upper), the arm's
    first kept within v1's bound of its joint as measured before the step."""
    env = shared_env(task, num_envs=2, obs=("state",))
    env.reset(seed=2)
    lo, hi = joint_limits(env)
    cols = action_joint_cols(env)
    speed = np.array([a.speed_scale for a in env.robot.actions])
    ctrl_scale = np.array([a.ctrl_scale for a in env.robot.actions])
    actuators = [
        mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_ACTUATOR, a.actuator)
        for a in env.robot.actions
    ]
    rng = np.random.default_rng(2)
    k, bound = env.robot.arm_actions, env.task.arm_target_bound  # v1's bound on the arm
    for _ in range(3):
        before, q = env.targets.copy(), env.target_q.copy()
        a = rng.uniform(-2, 2, (env.num_envs, env.action_dim))  # half of them beyond the limits
        env.step(a)
        step = speed * DT * ACTION_SCALE * np.clip(a, -1, 1)
        expected = before + step
        expected[:, :k] = np.clip(expected[:, :k], q[:, :k] - bound, q[:, :k] + bound)
        expected = np.clip(expected, lo[cols], hi[cols])
        np.testing.assert_allclose(env.targets, expected, atol=1e-12)
        assert np.abs(env.targets - before).max() <= 0.125 + 1e-12
        for i, d in enumerate(env.datas):
            np.testing.assert_allclose(d.ctrl[actuators], ctrl_scale * env.targets[i], atol=1e-9)


@pytest.mark.parametrize("task", ["FrankaPick", "KukaPick"])
@pytest.mark.parametrize("unbounded", [{"version": 0}, {"arm_target_bound": 0}])
def test_v1_bounds_the_arm_targets_only(make_env, task: str, unbounded: dict) -> None:
    """Pressed on the table, the stalled arm's targets run ahead of its joints under v0's rule
    (or v1 with the bound off); under v1 each arm target stops ARM_TARGET_BOUND ahead of the
    joint measured before the step, and the gripper or hand keeps the plain rule."""
    lead = ARM_TARGET_BOUND
    plain = make_env(make_task(task, **unbounded), num_envs=1, arm_contact_force=1e12)
    bounded = make_env(task, num_envs=1, obs=("state",), arm_contact_force=1e12)
    assert bounded.task.arm_target_bound == lead and plain.task.arm_target_bound is None
    k, cols = bounded.robot.arm_actions, action_joint_cols(bounded)
    lo, hi = joint_limits(bounded)
    speed = np.array([a.speed_scale for a in bounded.robot.actions])
    leads = {}
    for env in (plain, bounded):
        env.reset(seed=0)
        worst = 0.0
        for _ in range(90):
            a = drive_into_table(env)
            a[:, k:] = -1.0  # close the gripper / hand fully: its targets pass its joints
            q_before, before = joint_state(env)[0][:, cols], env.targets.copy()
            env.step(a)
            expected_hand = np.clip(before + speed * DT * ACTION_SCALE * a, lo[cols], hi[cols])
            np.testing.assert_allclose(env.targets[:, k:], expected_hand[:, k:], atol=1e-12)
            worst = max(worst, float(np.abs(env.targets[:, :k] - q_before[:, :k]).max()))
        leads[env is bounded] = worst
    assert leads[False] > 2 * lead  # the stall winds the targets up
    assert lead - 0.02 <= leads[True] <= lead + 1e-9  # stopped at the bound, not short of it


@pytest.mark.parametrize("task", ["FrankaPick", "KukaPick"])
def test_target_q_is_the_measured_joint_of_each_target(make_env, task: str) -> None:
    env = make_env(task, num_envs=2, obs=("state",))
    env.reset(seed=3)
    cols = action_joint_cols(env)
    np.testing.assert_allclose(env.target_q, env.targets, atol=1e-12)  # target = q at reset
    env.step(np.ones((2, env.action_dim), np.float32))
    np.testing.assert_allclose(env.target_q, joint_state(env)[0][:, cols], atol=1e-12)
    assert np.abs(env.target_q - env.targets).max() > 0.01  # the joints lag their targets


@pytest.mark.parametrize("bad", [-0.1, True, "far"])
def test_arm_target_bound_must_be_a_non_negative_number(bad: object) -> None:
    with pytest.raises(ValueError, match="arm_target_bound must be a number of radians >= 0"):
        make_task("FrankaReach", arm_target_bound=bad)


@pytest.mark.parametrize("task", ALL_TASKS)
def test_actions_are_clipped_not_rejected(shared_env, task: str) -> None:
    """Out-of-range actions act as their clipped values, and the penalty uses the clipped values."""
    env = shared_env(task, num_envs=2, obs=("state",))
    signs = np.where(np.random.default_rng(3).random((2, env.action_dim)) < 0.5, -1.0, 1.0)
    env.reset(seed=3)
    obs_big, reward_big, _, _, info_big = env.step(2.0 * signs)
    env.reset(seed=3)
    obs_one, reward_one, _, _, info_one = env.step(signs)
    torch.testing.assert_close(obs_big["state"], obs_one["state"], rtol=0, atol=0)
    torch.testing.assert_close(reward_big, reward_one, rtol=0, atol=0)
    penalty = info_big["reward_terms"]["action_penalty"].numpy()
    np.testing.assert_allclose(penalty, -PENALTY * env.action_dim, rtol=1e-6)


# -- episode ends -------------------------------------------------------------------------------
@pytest.mark.parametrize("task", ALL_TASKS)
def test_truncation_at_episode_length(shared_env, task: str) -> None:
    env = shared_env(task, num_envs=1, obs=("state",))
    length = env.episode_length
    assert length == (200 if "Reach" in task else 500)
    obs = env.reset(seed=0)
    zeros = np.zeros((1, env.action_dim))
    rewards = []
    for t in range(1, length):
        obs, reward, terminated, truncated, info = env.step(zeros)
        rewards.append(reward.item())
        assert not terminated.any() and not truncated.any(), f"episode ended at step {t}"
        assert env.episode_step[0] == t
    obs, reward, terminated, truncated, info = env.step(zeros)
    rewards.append(reward.item())
    assert truncated.tolist() == [True] and terminated.tolist() == [False]
    assert info["done"].tolist() == [True]
    assert info["episode_length"].tolist() == [length]
    np.testing.assert_allclose(info["episode_return"].item(), sum(rewards), rtol=1e-4)
    # The env has reset in the same step: a new episode starts at rest.
    assert env.episode_step[0] == 0 and env.episode_return[0] == 0
    final = info["final_obs"]["state"]
    assert final.shape == obs["state"].shape
    assert not torch.allclose(final, obs["state"])
    np.testing.assert_array_equal(obs["state"][0, env.robot.dof : 2 * env.robot.dof], 0.0)
    # The next step is step 1 of the new episode.
    _, _, terminated, truncated, info = env.step(zeros)
    assert not terminated.any() and not truncated.any()
    assert info["episode_length"].tolist() == [1]


@pytest.mark.parametrize("task", TABLE_TASKS)
def test_arm_on_table_terminates_and_resets_only_that_env(make_env, task: str) -> None:
    env = make_env(task, num_envs=2, obs=("pixels", "state"), image_size=32)
    env.reset(seed=0)
    actions = drive_into_table(env)
    actions[1] = 0.0  # env 1 holds still
    steps, terminated = 0, torch.zeros(2, dtype=torch.bool)
    while not terminated[0]:
        steps += 1
        assert steps <= 60, "driving the arm down for 60 steps never ended the episode"
        obs, reward, terminated, truncated, info = env.step(actions)
        assert not terminated[1] and not truncated.any()
    assert steps > 2  # the reset pose itself touches nothing
    assert info["arm_contact"].tolist() == [True, False]
    assert info["done"].tolist() == [True, False]
    assert info["episode_length"].tolist() == [steps, steps]
    assert env.episode_step.tolist() == [0, steps]
    final = info["final_obs"]
    # env 0 restarted; env 1 goes on, so its final and new observations are the same.
    assert not torch.allclose(final["state"][0], obs["state"][0])
    assert not torch.equal(final["pixels"][0], obs["pixels"][0])
    torch.testing.assert_close(final["state"][1], obs["state"][1], rtol=0, atol=0)
    assert torch.equal(final["pixels"][1], obs["pixels"][1])
    np.testing.assert_array_equal(obs["state"][0, env.robot.dof : 2 * env.robot.dof], 0.0)
    # The pixels of both envs show their wrist cameras now.
    for i in range(2):
        frame = env.render_camera(i, "wrist", (env.image_size, env.image_size))
        np.testing.assert_array_equal(obs["pixels"][i].permute(1, 2, 0).numpy(), frame)


@pytest.mark.parametrize("task", TABLE_TASKS)
def test_arm_contact_threshold_is_a_force(make_env, task: str) -> None:
    """With an unreachable threshold the same motion presses on the table without ending."""
    env = make_env(task, num_envs=1, obs=("state",), arm_contact_force=1e12)
    env.reset(seed=0)
    peak = 0.0
    for _ in range(60):
        _, _, terminated, truncated, info = env.step(drive_into_table(env))
        assert not terminated.any() and not truncated.any() and not info["arm_contact"].any()
        peak = max(peak, float(env.readings.touch.max()))
    assert peak > 1.0  # the arm did press on the table


@pytest.mark.parametrize("task", ALL_TASKS)
def test_same_seed_same_rollout(make_env, task: str) -> None:
    kwargs = {"num_envs": 2, "obs": OBS_KEYS, "image_size": 32}
    a, b = make_env(task, seed=7, **kwargs), make_env(task, seed=7, **kwargs)
    c = make_env(task, seed=8, **kwargs)
    obs_a, obs_b, obs_c = a.reset(seed=7), b.reset(seed=7), c.reset(seed=8)
    first = {k: v.clone() for k, v in obs_a.items()}
    for key in OBS_KEYS:
        assert torch.equal(obs_a[key], obs_b[key]), key
    assert not torch.allclose(obs_a["state"], obs_c["state"])
    assert not torch.equal(obs_a["pixels"], obs_c["pixels"])

    rng = np.random.default_rng(0)
    for _ in range(8):
        actions = rng.uniform(-1, 1, (2, a.action_dim))
        out_a, out_b = a.step(actions), b.step(actions)
        for key in OBS_KEYS:
            assert torch.equal(out_a[0][key], out_b[0][key]), key
        for k in (1, 2, 3):
            assert torch.equal(out_a[k], out_b[k])
        for name, term in out_a[4]["reward_terms"].items():
            assert torch.equal(term, out_b[4]["reward_terms"][name]), name
    # reset(seed) restarts the randomisation: the first episode again.
    again = a.reset(seed=7)
    for key in OBS_KEYS:
        assert torch.equal(again[key], first[key]), key


# -- bad input ----------------------------------------------------------------------------------
def test_unknown_task_lists_registered_names() -> None:
    for make in (make_task, PixMCEnv):
        with pytest.raises(UnknownTaskError) as err:
            make("FrankaRech")
        assert isinstance(err.value, KeyError)
        message = str(err.value)
        assert "FrankaRech" in message
        for name in TASKS:
            assert name in message


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"obs": ("pixels", "depth")}, "depth"),
        ({"obs": ()}, "observation"),
        ({"num_envs": 0}, "num_envs"),
        ({"image_size": 4}, "image_size"),
        ({"visual": "pretty"}, "pretty"),
    ],
)
def test_bad_constructor_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PixMCEnv(ALL_TASKS[0], **{"obs": ("pixels", "proprio"), **kwargs})


def test_a_state_env_takes_any_image_size_as_it_renders_nothing() -> None:
    with PixMCEnv(ALL_TASKS[0], 1, obs=("state",), image_size=7) as env:
        assert env.reset(seed=0)["state"].shape[0] == 1


@pytest.mark.parametrize("task", ALL_TASKS)
def test_wrong_action_shape(shared_env, task: str) -> None:
    env = shared_env(task, num_envs=2, obs=("state",))
    env.reset(seed=0)
    n, a = env.num_envs, env.action_dim
    before = snapshot(env)
    for shape in [(n, a + 1), (n, a - 1), (n + 1, a), (a,), (n * a,), (n, a, 1), ()]:
        with pytest.raises(ValueError, match="shape"):
            env.step(np.zeros(shape))
    after = snapshot(env)
    for key in before:
        np.testing.assert_array_equal(after[key], before[key], err_msg=key)


def test_action_dtypes_torch_and_numpy(make_env) -> None:
    """bf16 and other float tensors step like float64 ones; complex actions are refused, as is
    anything that is not numbers, and the env state stays as it was."""
    env, ref = make_env("FrankaReach"), make_env("FrankaReach")
    env.reset(seed=0)
    ref.reset(seed=0)
    a = torch.full((2, env.action_dim), 0.5)  # exact in bf16
    out, expected = env.step(a.to(torch.bfloat16)), ref.step(a.double().numpy())
    np.testing.assert_array_equal(out[0]["state"].numpy(), expected[0]["state"].numpy())
    before = snapshot(env)
    for bad, match in (
        (a.to(torch.complex64), "real numbers, got a complex tensor"),
        (a.numpy().astype(np.complex128), "real numbers, got a complex array"),
        ([["x"] * env.action_dim] * 2, "array of numbers"),
        # numpy would read these as floats: numeric strings, bytes, dates and durations
        (np.full((2, env.action_dim), "0.5"), "array of numbers, got dtype <U3"),
        (np.full((2, env.action_dim), b"0.5"), "array of numbers, got dtype"),
        (np.zeros((2, env.action_dim), "datetime64[s]"), "got dtype datetime64"),
        (np.zeros((2, env.action_dim), "timedelta64[s]"), "got dtype timedelta64"),
    ):
        with pytest.raises(ValueError, match=match):
            env.step(bad)
    after = snapshot(env)
    for key in before:
        np.testing.assert_array_equal(after[key], before[key], err_msg=key)


@pytest.mark.parametrize("task", ALL_TASKS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_actions_leave_state_untouched(make_env, task: str, bad: float) -> None:
    env, twin = make_env(task, seed=5), make_env(task, seed=5)
    rng = np.random.default_rng(5)
    first = rng.uniform(-1, 1, (2, env.action_dim))
    env.step(first)
    twin.step(first)
    before = snapshot(env)
    actions = rng.uniform(-1, 1, (2, env.action_dim))
    poisoned = actions.copy()
    poisoned[1, 2] = bad
    with pytest.raises(ValueError, match=r"envs \[1\]"):
        env.step(poisoned)
    with pytest.raises(ValueError):
        env.step(torch.from_numpy(poisoned))
    after = snapshot(env)
    for key in before:
        np.testing.assert_array_equal(after[key], before[key], err_msg=key)
    out, ref = env.step(actions), twin.step(actions)
    assert torch.equal(out[0]["state"], ref[0]["state"])
    assert torch.equal(out[1], ref[1])
    for d, e in zip(env.datas, twin.datas, strict=True):
        np.testing.assert_array_equal(d.qpos, e.qpos)
        np.testing.assert_array_equal(d.qvel, e.qvel)


def test_step_after_close(make_env) -> None:
    env = make_env(ALL_TASKS[0], num_envs=1)
    env.close()
    env.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros((1, env.action_dim)))


def test_context_manager_closes() -> None:
    with PixMCEnv(ALL_TASKS[0], num_envs=1, obs=("state",)) as env:
        env.step(np.zeros((1, env.action_dim)))
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros((1, env.action_dim)))


def test_unclosed_env_does_not_block_exit() -> None:
    """An env left open (no close(), no `with`) must not hang the interpreter at exit."""
    script = textwrap.dedent(
        f"""
        from mvp.envs import PixMCEnv
        env = PixMCEnv({ALL_TASKS[0]!r}, num_envs=1, obs=("state",))
        print("built", flush=True)
        """
    )
    try:  # building takes seconds; a hang at exit never ends
        proc = subprocess.run(
            [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=False
        )
    except subprocess.TimeoutExpired:
        pytest.fail("the interpreter did not exit within 60 s")
    assert proc.stdout.strip() == "built" and proc.returncode == 0, proc.stderr[-2000:]


@pytest.mark.parametrize("task", ["FrankaPick", "KukaPick"])
def test_the_robot_in_the_model_is_public(shared_env, task: str) -> None:
    """What a controller acting through the action space needs (the scripted solvers use it):
    joint addresses, the joint each action drives, actuators, the target step per action."""
    env = shared_env(task)
    env.reset(seed=0)
    m, robot = env.model, env.robot
    for k, name in enumerate(robot.joints):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert (
            env.qpos_addresses[k] == m.jnt_qposadr[j] and env.qvel_addresses[k] == m.jnt_dofadr[j]
        )
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in env.actuator_ids]
    assert names == [a.actuator for a in robot.actions]
    assert [robot.joints[j] for j in env.action_joints] == [a.joints[0] for a in robot.actions]
    assert env.target_step.shape == (env.action_dim,) and (env.target_step > 0).all()
    env.target_step[:] = 0  # a copy: the env keeps its own
    assert (env.target_step > 0).all()


POINTS = {"Reach": ["goal"], "Cabinet": ["handle"], "Pick": ["object"], "Move": ["object", "goal"]}


@pytest.mark.parametrize("task", ALL_TASKS)
def test_points_in_view_are_the_tasks_points_of_interest(shared_env, task: str) -> None:
    env = shared_env(task, num_envs=2, obs=("state",))
    env.reset(seed=3)
    kind = type(env.task).__name__
    seen = env.points_in_view()
    assert list(seen) == POINTS[kind]
    r = env.readings
    where = {"goal": getattr(env.task, "goal", None), "handle": r.extra.get("handle")}
    where["object"] = r.extra.get("object")
    for name, flags in seen.items():
        assert flags.dtype == bool and flags.shape == (2,)
        np.testing.assert_array_equal(flags, env.in_wrist_view(where[name]))


def test_construction_arguments_are_checked_by_name() -> None:
    for kwargs, match in (
        ({"num_envs": 2.5}, "num_envs must be an integer, got 2.5"),
        ({"num_envs": "4"}, "num_envs must be an integer, got '4'"),
        ({"num_envs": True}, "num_envs must be an integer, got True"),
        ({"image_size": "64"}, "image_size must be an integer, got '64'"),
        ({"seed": 1.5}, "seed must be an integer"),
        ({"num_workers": 1.0}, "num_workers must be an integer or None"),
    ):
        with pytest.raises(TypeError, match=match):
            PixMCEnv("FrankaReach", **({"num_envs": 1, "obs": ("state",)} | kwargs))
    for obs in ((), "state"):
        with pytest.raises(ValueError, match="obs must be a sequence of observation keys, one"):
            PixMCEnv("FrankaReach", 1, obs=obs)
