"""The task registry: every PixMC task by name."""

from __future__ import annotations

from collections.abc import Callable

from mvp.envs.robots import FRANKA, KUKA
from mvp.envs.tasks.base import Readings, Task
from mvp.envs.tasks.reach import Reach

TASKS: dict[str, Callable[[], Task]] = {
    "FrankaReach": lambda: Reach(FRANKA),
    "KukaReach": lambda: Reach(KUKA),
}


class UnknownTaskError(KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


def make_task(name: str) -> Task:
    """A fresh task object; an unknown name lists the registered ones."""
    if name not in TASKS:
        raise UnknownTaskError(f"unknown task '{name}'; registered tasks: {', '.join(TASKS)}")
    task = TASKS[name]()
    task.name = name
    return task


__all__ = ["TASKS", "Readings", "Task", "UnknownTaskError", "make_task"]
