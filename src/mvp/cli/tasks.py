"""`mvp tasks`: the registered tasks with their robot, sizes and episode length."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TasksConfig:
    """List the registered PixMC tasks."""

    details: bool = False
    """Also build each task to print its action, proprio and state sizes (takes a few seconds)."""


def main(cfg: TasksConfig) -> None:
    from mvp.envs import TASKS, PixMCEnv, make_task

    for name in TASKS:
        task = make_task(name)
        line = f"{name:<16} robot={task.robot.name:<7} episode_length={task.episode_length}"
        if cfg.details:
            with PixMCEnv(name, 1, obs=("state",)) as env:
                line += f" action={env.action_dim} proprio={env.proprio_dim} state={env.state_dim}"
        print(line)
