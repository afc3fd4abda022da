"""Task presets: the paper's budgets and learning rates, and the v1 Move critic on standardised
returns, chosen once when a run's config is made and kept in it."""

from __future__ import annotations

from dataclasses import replace

import pytest
import tyro

from mvp.rl.config import TrainConfig, config_from_dict
from mvp.rl.presets import preset_iterations, preset_learning_rate, preset_normalize_value


def test_paper_budgets_and_learning_rates() -> None:
    assert [preset_iterations(t) for t in ("KukaReach", "FrankaCabinet", "KukaPick")] == [
        500,
        1000,
        2000,
    ]
    assert preset_learning_rate("FrankaMove") == 1.5e-3 and preset_learning_rate("KukaMove") == 5e-4


def test_move_and_cabinet_critic_preset_is_fixed_in_the_config() -> None:
    assert preset_normalize_value("FrankaMove", 1) and preset_normalize_value("KukaMove", 1)
    assert preset_normalize_value("FrankaCabinet", 1) and preset_normalize_value("KukaCabinet", 1)
    assert not preset_normalize_value("FrankaMove", 0)  # v0 keeps the paper's learner
    assert not preset_normalize_value("FrankaCabinet", 0)
    assert not preset_normalize_value("FrankaPick", 1) and not preset_normalize_value("Nope", 1)
    assert tyro.cli(TrainConfig, args=["--task", "FrankaMove"]).ppo.normalize_value is True
    assert tyro.cli(TrainConfig, args=["--task", "FrankaReach"]).ppo.normalize_value is False
    off = ["--task", "FrankaMove", "--ppo.normalize-value", "False"]
    assert tyro.cli(TrainConfig, args=off).ppo.normalize_value is False  # the flag overrides
    v0 = ["--task", "FrankaMove", "--task-version", "0"]
    assert tyro.cli(TrainConfig, args=v0).ppo.normalize_value is False
    # A stored config keeps what its run had, whatever the preset says now.
    stored = {"task": "FrankaMove", "task_version": 1, "ppo": {"normalize_value": False}}
    assert config_from_dict(stored).ppo.normalize_value is False


def test_the_preset_reaches_the_model(make_env) -> None:
    from mvp.rl.build import build_model

    env = make_env("FrankaMove", num_envs=1)
    model, _ = build_model(TrainConfig(task="FrankaMove"), env)
    assert model.value_norm is not None
    plain, _ = build_model(TrainConfig(task="FrankaMove", task_version=0), env)
    assert plain.value_norm is None


def test_a_task_registered_from_outside_is_one_class_and_one_call(monkeypatch) -> None:
    """Adding a task: its class (here a Reach with another preset) and register_task; mvp train
    takes its presets, make_task makes it. One without a preset for its robot is refused where
    a preset is needed, naming it."""
    from mvp.envs import tasks
    from mvp.envs.robots import FRANKA
    from mvp.envs.tasks import MissingPresetError, TrainingPreset, register_task
    from mvp.envs.tasks.reach import Reach

    class LongReach(Reach):
        robots = {
            "franka": replace(
                Reach.robots["franka"], preset=TrainingPreset(70, 2e-4, normalize_value=True)
            )
        }

    class NoPresetReach(Reach):
        robots = {"franka": replace(Reach.robots["franka"], preset=None)}

    monkeypatch.setattr(tasks, "TASKS", dict(tasks.TASKS))  # registered for this test only
    register_task("LongReach", LongReach, FRANKA)
    register_task("NoPresetReach", NoPresetReach, FRANKA)
    cfg = tyro.cli(TrainConfig, args=["--task", "LongReach"])
    assert (cfg.total_iterations, cfg.lr, cfg.ppo.normalize_value) == (70, 2e-4, True)
    assert isinstance(tasks.make_task("LongReach"), LongReach)
    with pytest.raises(MissingPresetError, match="'NoPresetReach' has no PPO preset.*--iterations"):
        _ = TrainConfig(task="NoPresetReach").total_iterations
    given = TrainConfig(task="NoPresetReach", iterations=3, learning_rate=1e-3)
    assert (given.total_iterations, given.lr, given.ppo.normalize_value) == (3, 1e-3, False)
    with pytest.raises(ValueError, match="registered already"):
        register_task("LongReach", LongReach, FRANKA)
