"""The task registry: every PixMC task by name.

    make_task("FrankaPick")                                # the benchmark task
    make_task("FrankaPick", object="sphere", distractor="colour")   # a variant (options)
    PixMCEnv(make_task("KukaMove", object="can.stl"), num_envs=64)

A registry entry is a constructor that takes the robot's task options as keywords.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from functools import partial
from typing import Any

from mvp.envs.robots import FRANKA, KUKA
from mvp.envs.tasks.base import Readings, Task
from mvp.envs.tasks.cabinet import Cabinet
from mvp.envs.tasks.move import Move
from mvp.envs.tasks.pick import Pick
from mvp.envs.tasks.reach import Reach

TASKS: dict[str, Callable[..., Task]] = {
    "FrankaReach": partial(Reach, FRANKA),
    "KukaReach": partial(Reach, KUKA),
    "FrankaCabinet": partial(Cabinet, FRANKA),
    "KukaCabinet": partial(Cabinet, KUKA),
    "FrankaPick": partial(Pick, FRANKA),
    "KukaPick": partial(Pick, KUKA),
    "FrankaMove": partial(Move, FRANKA),
    "KukaMove": partial(Move, KUKA),
}


class UnknownTaskError(KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


def task_options(name: str) -> dict[str, Any]:
    """The options of a registered task with their defaults, e.g. {"object": "box", ...}."""
    params = list(inspect.signature(TASKS[name]).parameters.values())
    return {p.name: p.default for p in params if p.default is not inspect.Parameter.empty}


def make_task(name: str, **options: Any) -> Task:
    """A fresh task object; an unknown name lists the registered ones, an unknown option the
    task's options (bad option values raise ValueError from the task)."""
    if name not in TASKS:
        raise UnknownTaskError(f"unknown task '{name}'; registered tasks: {', '.join(TASKS)}")
    valid = task_options(name)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(
            f"task '{name}' has no option {', '.join(map(repr, unknown))}; "
            f"its options: {', '.join(valid) or 'none'}"
        )
    task = TASKS[name](**options)
    task.name = name
    return task


__all__ = ["TASKS", "Readings", "Task", "UnknownTaskError", "make_task", "task_options"]
