"""Per-task PPO presets: the paper's iteration budgets and learning rates, and the one change
from the paper's settings a task's preset makes (the critic of the v1 Move and Cabinet tasks)."""

from __future__ import annotations

ITERATIONS = {"Reach": 500, "Cabinet": 1000, "Pick": 2000, "Move": 2000}
"""Iterations of 256 envs x 32 steps: 4.1 M / 8.2 M / 16.4 M env steps."""

LEARNING_RATES = {
    "FrankaReach": 1e-3,
    "FrankaCabinet": 1e-3,
    "FrankaPick": 1e-3,
    "FrankaMove": 1.5e-3,
    "KukaReach": 1.5e-3,
    "KukaCabinet": 5e-4,
    "KukaPick": 5e-4,
    "KukaMove": 5e-4,
}
"""The paper's best learning rates for pixels with the MVP encoder; used for every observation
type unless overridden (the paper's protocol searches {5e-4, 1e-3, 1.5e-3})."""


def task_family(task: str) -> str:
    for family in ITERATIONS:
        if task.endswith(family):
            return family
    raise KeyError(f"no PPO preset for task '{task}'; families: {', '.join(ITERATIONS)}")


def preset_iterations(task: str) -> int:
    return ITERATIONS[task_family(task)]


def preset_learning_rate(task: str) -> float:
    return LEARNING_RATES.get(task, 1e-3)


NORMALIZE_VALUE = {"Cabinet": True, "Move": True}
"""Task families (rules version 1 on) whose critic fits standardised returns
(`--ppo.normalize-value`): their returns reach the thousands, where the paper's value clip (0.1
per update) leaves the critic's error large. Why, and what it changed: docs/notes/move-shaping.md
(Move) and docs/notes/oracle-v1.md (Cabinet); KukaMove has the preset by analogy with FrankaMove."""


def preset_normalize_value(task: str, version: int) -> bool:
    try:
        family = task_family(task)
    except KeyError:  # an unknown task: refused, with the valid names, where the task is made
        return False
    return version >= 1 and NORMALIZE_VALUE.get(family, False)
