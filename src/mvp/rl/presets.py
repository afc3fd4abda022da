"""Per-task PPO presets from the paper: iteration budgets and learning rates."""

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
