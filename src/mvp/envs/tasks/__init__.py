"""The task registry: every PixMC task by name.

    make_task("FrankaPick")                                # the benchmark task (PixMC v1)
    make_task("FrankaPick", version=0)                     # the first draft's rules
    make_task("FrankaPick", object="sphere", distractor="colour")   # a variant (options)
    PixMCEnv(make_task("KukaMove", object="can.stl"), num_envs=64)
    make_task("KukaCabinet", **parse_task_options("KukaCabinet", ["pull=true"]))  # from a CLI

A registry entry is a constructor that takes the rule version and the task options as keywords.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

from mvp.envs.robots import FRANKA, KUKA
from mvp.envs.tasks.base import VERSION, VERSIONS, Readings, Task, check_version
from mvp.envs.tasks.cabinet import Cabinet
from mvp.envs.tasks.move import Move
from mvp.envs.tasks.pick import Pick
from mvp.envs.tasks.reach import Reach
from mvp.errors import UserError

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


class UnknownTaskError(UserError, KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


def _defaults(fn: Callable[..., Any]) -> dict[str, Any]:
    params = inspect.signature(fn).parameters.values()
    empty = inspect.Parameter.empty
    return {p.name: p.default for p in params if p.default is not empty and p.name != "version"}


def task_options(name: str) -> dict[str, Any]:
    """The options of a registered task with their defaults, e.g. {"object": "box", ...}; None
    means the task version's rule. The version itself is not an option (`make_task`'s
    `version`)."""
    entry = TASKS[name]
    task_class = entry.func if isinstance(entry, partial) else entry
    options: dict[str, Any] = {}
    for klass in reversed(inspect.getmro(task_class)):  # a subclass's options after its base's
        if issubclass(klass, Task) and klass is not Task and "__init__" in vars(klass):
            options.update(_defaults(klass.__init__))
    return {**options, **_defaults(Task.__init__)}


def parse_task_options(name: str, items: Sequence[str]) -> dict[str, Any]:
    """Command-line task options, `["object=sphere", "pull=true"]`, as make_task keywords:
    `true`/`false`/`none` (any case), then integers, then numbers, else the text as it is.
    A malformed item or an option the task does not have is an error that lists its options."""
    options: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            valid = (
                (", ".join(task_options(name)) or "none") if name in TASKS else "see `mvp tasks`"
            )
            raise ValueError(f"task option {item!r} is not KEY=VALUE; {name}'s options: {valid}")
        options[key] = _option_value(text)
    return options


def _option_value(text: str) -> Any:
    words = {"true": True, "false": False, "none": None}
    if text.lower() in words:
        return words[text.lower()]
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def make_task(name: str, version: int = VERSION, **options: Any) -> Task:
    """A fresh task object under the rules of `version` (the benchmark's by default); an unknown
    name lists the registered ones, an unknown option the task's options, an unknown version
    the versions (bad option values raise ValueError from the task)."""
    if name not in TASKS:
        raise UnknownTaskError(f"unknown task '{name}'; registered tasks: {', '.join(TASKS)}")
    valid = task_options(name)
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(
            f"task '{name}' has no option {', '.join(map(repr, unknown))}; "
            f"its options: {', '.join(valid) or 'none'}"
        )
    task = TASKS[name](version=check_version(version), **options)
    task.name = name
    return task


__all__ = [
    "TASKS",
    "VERSION",
    "VERSIONS",
    "Readings",
    "Task",
    "UnknownTaskError",
    "make_task",
    "parse_task_options",
    "task_options",
]
