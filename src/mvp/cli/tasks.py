"""`mvp tasks`: the registered tasks with their rule version, robot, episode length, options
(as the version sets them; `mvp train --task-options KEY=VALUE ...`) and sizes."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TasksConfig:
    """List the registered PixMC tasks."""

    details: bool = False
    """Also build each task to print its action, proprio and state sizes (takes a few seconds)."""
    version: int = -1
    """Rule version to list (-1: the benchmark's; 0: the first draft's, for comparison)."""
    options: bool = False
    """Also list each task's options one per line: type, default, and the value the version
    gives it (`--task-options NAME=VALUE` of mvp train, eval and data collect)."""


def main(cfg: TasksConfig) -> None:
    from mvp.envs import TASKS, VERSION, PixMCEnv, make_task
    from mvp.envs.tasks import task_option_specs, task_options

    version = VERSION if cfg.version == -1 else cfg.version
    for name in TASKS:
        task = make_task(name, version)
        line = f"{task.id:<19} robot={task.robot.name:<7} episode_length={task.episode_length}"
        # Each option as the version sets it: a default of None is the version's rule.
        options = " ".join(f"{k}={getattr(task, k, v)}" for k, v in task_options(name).items())
        line += f" options: {options or 'none'}"
        if cfg.details:
            with PixMCEnv(task, 1, obs=("state",)) as env:
                line += f" action={env.action_dim} proprio={env.proprio_dim} state={env.state_dim}"
        print(line)
        if cfg.options:
            for option in task_option_specs(name).values():
                value = getattr(task, option.name, option.default)
                print(
                    f"    {option.name:<17} {option.type:<15} default {option.default!r}"
                    + (f" (v{version}: {value!r})" if option.default is None else "")
                )
