"""The task registry: every PixMC task by name.

    make_task("FrankaPick")                                # the benchmark task (PixMC v1)
    make_task("FrankaPick", version=0)                     # the first draft's rules
    make_task("FrankaPick", object="sphere", distractor="colour")   # a variant (options)
    PixMCEnv(make_task("KukaMove", object="can.stl"), num_envs=64)
    make_task("KukaCabinet", **parse_task_options("KukaCabinet", ["pull=true"]))  # from a CLI

A registry entry is a constructor that takes the rule version and the task options as keywords;
`register_task(name, TaskClass, robot)` adds one (a task of your own: its file, with its rewards,
success, options and per-robot `robots`, and this one call).
"""

from __future__ import annotations

import inspect
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

from mvp.envs.robots import FRANKA, KUKA, Robot
from mvp.envs.tasks.base import (
    VERSION,
    VERSIONS,
    Readings,
    RobotSetup,
    Task,
    TrainingPreset,
    check_version,
)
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


def register_task(name: str, task_class: type[Task], robot: Robot) -> None:
    """Register `task_class` for `robot` under `name` (`make_task(name)` makes
    `task_class(robot, version=..., **options)`); the preset of `task_class.robots[robot.name]`
    gives `mvp train` its defaults. A name already registered is refused."""
    if name in TASKS:
        raise ValueError(f"task '{name}' is registered already")
    if not (isinstance(task_class, type) and issubclass(task_class, Task)):
        raise TypeError(f"{task_class!r} is not a Task subclass")
    TASKS[name] = partial(task_class, robot)


class MissingPresetError(UserError, KeyError):
    """A registered task has no PPO preset for its robot."""

    def __str__(self) -> str:  # (KeyError's str() is the repr of its message)
        return str(self.args[0])


def task_preset(name: str) -> TrainingPreset:
    """The PPO defaults of a registered task (its class's `robots` entry for its robot); a task
    without one is a MissingPresetError that names it and what to give instead."""
    if name not in TASKS:
        raise UnknownTaskError(f"unknown task '{name}'; registered tasks: {', '.join(TASKS)}")
    entry = TASKS[name]
    task_class = entry.func if isinstance(entry, partial) else entry
    robot = entry.args[0] if isinstance(entry, partial) and entry.args else None
    setup = getattr(task_class, "robots", {}).get(getattr(robot, "name", None))
    preset = getattr(setup, "preset", None)
    if preset is None:
        raise MissingPresetError(
            f"task '{name}' has no PPO preset for its robot: give --iterations and "
            f"--learning-rate, or set the preset of {task_class.__name__}.robots"
            f"[{getattr(robot, 'name', 'ROBOT')!r}] (a RobotSetup)"
        )
    return preset


class UnknownTaskError(UserError, KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


@dataclass(frozen=True)
class TaskOption:
    """One option of a task's constructor: its type (from the annotation) and default."""

    name: str
    type: str
    """`flag` (true / false / none: the version's rule), `number`, `number or none`, `text` or
    `text or none`."""
    default: Any

    def parse(self, task: str, text: str) -> Any:
        """The value of `text` (from `--task-options NAME=TEXT`), or a ValueError that names
        the option and the type it takes."""
        word = text.lower()
        if word == "none" and self.type in ("flag", "number or none", "text or none"):
            return None
        if self.type == "flag":
            if word in ("true", "false"):
                return word == "true"
        elif self.type in ("number", "number or none"):
            try:
                return float(text)
            except ValueError:
                pass
        else:
            return text
        raise ValueError(f"{task} option {self.name} takes {_TYPE_WORDS[self.type]}, got {text!r}")


_TYPE_WORDS = {
    "flag": "true, false or none (the version's rule)",
    "number": "a number",
    "number or none": "a number or none (the version's rule)",
    "text": "a text",
    "text or none": "a text or none",
}


def _option_type(hint: Any) -> str:
    args = set(typing.get_args(hint)) or {hint}
    if bool in args:
        return "flag"
    if args & {int, float}:
        return "number or none" if type(None) in args else "number"
    return "text or none" if type(None) in args else "text"


def _options_of(fn: Callable[..., Any]) -> list[TaskOption]:
    hints = typing.get_type_hints(fn)
    params = inspect.signature(fn).parameters.values()
    empty = inspect.Parameter.empty
    return [
        TaskOption(p.name, _option_type(hints.get(p.name, str)), p.default)
        for p in params
        if p.default is not empty and p.name != "version"
    ]


def task_option_specs(name: str) -> dict[str, TaskOption]:
    """name -> TaskOption for each option of a registered task (its own, then its bases', then
    the rules every task has), in that order."""
    entry = TASKS[name]
    task_class = entry.func if isinstance(entry, partial) else entry
    options: dict[str, TaskOption] = {}
    for klass in reversed(inspect.getmro(task_class)):  # a subclass's options after its base's
        if issubclass(klass, Task) and klass is not Task and "__init__" in vars(klass):
            options.update({o.name: o for o in _options_of(klass.__init__)})
    return {**options, **{o.name: o for o in _options_of(Task.__init__)}}


def task_options(name: str) -> dict[str, Any]:
    """The options of a registered task with their defaults, e.g. {"object": "box", ...}; None
    means the task version's rule. The version itself is not an option (`make_task`'s
    `version`)."""
    return {k: o.default for k, o in task_option_specs(name).items()}


def parse_task_options(name: str, items: Sequence[str]) -> dict[str, Any]:
    """Command-line task options, `["object=sphere", "pull=true"]`, as make_task keywords,
    each parsed by its option's type (`mvp tasks --options`). A malformed item, an option the
    task does not have, one given twice or a value of the wrong type is an error that says what
    it takes."""
    if name not in TASKS:
        raise UnknownTaskError(f"unknown task '{name}'; registered tasks: {', '.join(TASKS)}")
    specs = task_option_specs(name)
    options: dict[str, Any] = {}
    given: dict[str, str] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key or key not in specs:
            what = "is not KEY=VALUE" if not sep or not key else "is not an option of the task"
            raise ValueError(
                f"task option {item!r} {what}; {name}'s options: {', '.join(specs) or 'none'}"
            )
        if key in given:
            raise ValueError(
                f"task option {key!r} is given twice ({given[key]!r} and {item!r}); give it once"
            )
        given[key] = item
        options[key] = specs[key].parse(name, text)
    return options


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
    "MissingPresetError",
    "RobotSetup",
    "TrainingPreset",
    "register_task",
    "task_preset",
    "VERSION",
    "VERSIONS",
    "Readings",
    "Task",
    "UnknownTaskError",
    "TaskOption",
    "make_task",
    "parse_task_options",
    "task_option_specs",
    "task_options",
]
