"""Per-task PPO presets, as each task's file declares them (the `TrainingPreset` of each robot's
`Task.robots` entry: the paper's iteration budgets and learning rates, and the critic on
standardised returns of the v1 Cabinet and Move tasks), read by the run config where a run names
none."""

from __future__ import annotations

from mvp.envs.tasks import MissingPresetError, UnknownTaskError, task_preset


def preset_iterations(task: str) -> int:
    return task_preset(task).iterations


def preset_learning_rate(task: str) -> float:
    return task_preset(task).learning_rate


def preset_normalize_value(task: str, version: int) -> bool:
    """Whether the task's critic fits standardised returns under rules `version`; False for an
    unknown task (refused, with the valid names, where the task is made) or one without a
    preset (it must give its budget and learning rate)."""
    try:
        preset = task_preset(task)
    except (UnknownTaskError, MissingPresetError):
        return False
    return version >= 1 and preset.normalize_value
