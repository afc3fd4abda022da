"""The Gymnasium adapter and the command line."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import mvp.envs  # noqa: F401  (registers mvp/<Task>-v0, -v1)
from mvp.cli import main
from mvp.envs import TASKS


@pytest.mark.parametrize("task", list(TASKS))
def test_make_vec_spaces_and_step(task: str) -> None:
    envs = gym.make_vec(f"mvp/{task}-v1", num_envs=2, obs=("pixels", "proprio"), image_size=32)
    try:
        assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
        obs, _ = envs.reset(seed=0)
        assert envs.observation_space.contains(obs)
        assert obs["pixels"].shape == (2, 3, 32, 32) and obs["pixels"].dtype == np.uint8
        envs.action_space.seed(0)
        obs, reward, terminated, truncated, infos = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(obs)
        assert reward.shape == (2,) and np.isfinite(reward).all()
        assert terminated.dtype == bool and truncated.dtype == bool
        assert set(infos["reward_terms"]) >= {"action_penalty"}
    finally:
        envs.close()


def test_gym_refuses_what_it_cannot_do_and_says_what_to_call() -> None:
    for make in (
        lambda: gym.make("mvp/FrankaReach-v1"),
        lambda: gym.make_vec("mvp/FrankaReach-v1", num_envs=2, vectorization_mode="sync"),
    ):
        with pytest.raises(gym.error.Error, match="is batched.*gym.make_vec.'mvp/FrankaReach-v1'"):
            make()
    with pytest.raises(ValueError, match="render_mode 'human' is not one of PixMC's.*rgb_array"):
        gym.make_vec("mvp/FrankaReach-v1", num_envs=2, render_mode="human")


def test_gym_final_obs_on_truncation() -> None:
    envs = gym.make_vec("mvp/FrankaReach-v1", num_envs=1, obs=("state",))
    try:
        envs.reset(seed=0)
        zeros = np.zeros((1, envs.single_action_space.shape[0]), np.float32)
        for _ in range(199):
            _, _, terminated, truncated, infos = envs.step(zeros)
            assert not truncated.any() and "final_obs" not in infos
        obs, _, terminated, truncated, infos = envs.step(zeros)
        assert truncated.all() and not terminated.any()
        assert infos["_final_obs"].all()
        assert not np.allclose(infos["final_obs"]["state"], obs["state"])
    finally:
        envs.close()


@pytest.mark.parametrize("version", [0, 1])
def test_gym_ids_carry_the_rule_version(version: int) -> None:
    def make():
        env_id = f"mvp/KukaCabinet-v{version}"
        return gym.make_vec(env_id, num_envs=1, obs=("state",), task_options={"pull": None})

    if version == 0:  # gymnasium tells the user of an older version about the newer one
        with pytest.warns(DeprecationWarning, match="upgrading to version `v1`"):
            envs = make()
    else:
        envs = make()
    try:
        task = envs.unwrapped.env.task
        assert task.id == f"KukaCabinet-v{version}"
        assert task.pull == (version == 1)
        assert task.arm_target_bound == (0.3 if version == 1 else None)
    finally:
        envs.close()


def test_cli_tasks_lists_registry(capsys: pytest.CaptureFixture[str]) -> None:
    main(["tasks"])
    out = capsys.readouterr().out
    for name in TASKS:
        assert f"{name}-v1 " in out
    main(["tasks", "--version", "0"])
    assert "FrankaMove-v0 " in capsys.readouterr().out


def test_cli_unknown_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as err:
        main(["nope"])
    assert err.value.code == 2
    assert "tasks" in capsys.readouterr().err


def test_cli_render_writes_png_and_mp4(tmp_path) -> None:
    import imageio.v3 as iio

    main(
        [
            "render",
            "--task",
            "FrankaReach",
            "--out",
            str(tmp_path),
            "--grid",
            "2",
            "--image-size",
            "32",
            "--video-size",
            "64",
            "--steps",
            "5",
        ]
    )
    grid = iio.imread(tmp_path / "wrist_grid.png")
    assert grid.shape == (64, 64, 3)
    assert grid.std() > 5  # a real image, not a blank frame
    assert (tmp_path / "episode.mp4").stat().st_size > 1000


def test_cli_render_unknown_task_lists_names(capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["render", "--task", "FrankaRech", "--out", "unused"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 1 and "Traceback" not in err
    assert err.startswith("mvp render: unknown task 'FrankaRech'; registered tasks: FrankaReach")
    with pytest.raises(KeyError, match="FrankaReach"):  # --debug: the exception itself
        main(["render", "--task", "FrankaRech", "--out", "unused", "--debug"])


def test_mvp_tasks_lists_each_option_with_its_type(capsys) -> None:
    main(["tasks", "--options"])
    out = capsys.readouterr().out
    assert "    carry_reward      flag            default None (v1: True)" in out
    assert "    mesh_scale        number          default 1.0" in out
    assert "    arm_target_bound  number or none  default None (v1: 0.3)" in out


def test_a_crash_in_native_code_under_a_command_prints_every_threads_stack() -> None:
    # A segmentation fault in a command (e.g. inside the OpenGL driver) must not die silently:
    # the command line enables faulthandler, which prints each Python thread's stack.
    import subprocess
    import sys

    script = (
        "import ctypes, threading, time\n"
        "from mvp.cli import main\n"
        "main(['tasks'])\n"
        "threading.Thread(target=time.sleep, args=(30,), name='idle', daemon=True).start()\n"
        "ctypes.string_at(0)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode != 0
    assert "Segmentation fault" in proc.stderr
    assert "Current thread 0x" in proc.stderr  # the crashing thread's stack
    assert "Thread 0x" in proc.stderr  # and the idle thread's


def test_the_command_line_runs_where_stderr_has_no_file_descriptor(monkeypatch, capsys) -> None:
    # A notebook's stderr has no fileno(): faulthandler cannot write there, and the command must
    # run anyway.
    import faulthandler
    import io
    import sys

    was = faulthandler.is_enabled()
    faulthandler.disable()
    try:
        monkeypatch.setattr(sys, "stderr", io.StringIO())
        main(["tasks"])
        assert not faulthandler.is_enabled()
    finally:
        monkeypatch.undo()
        if was:
            faulthandler.enable(file=sys.__stderr__, all_threads=True)
    assert "FrankaReach" in capsys.readouterr().out
