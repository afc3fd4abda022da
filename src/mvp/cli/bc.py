"""The imitation track: `mvp demos collect` (scripted-solver or expert demonstrations),
`mvp bc train` (behaviour cloning on frozen features or oracle state), `mvp bc eval` (closed
loop, with `mvp eval`'s code and files)."""

from __future__ import annotations

import json
from dataclasses import dataclass

from mvp.cli.train import EvalConfig, main_eval
from mvp.envs.core import IMAGE_SIZE
from mvp.imitation.bc import BCConfig
from mvp.runs.checks import check_numbers


@dataclass
class DemosConfig:
    """Collect demonstrations (robomimic HDF5 shards) into a folder: the scripted solver's, or a
    trained oracle-state PPO run's (`--expert RUN`)."""

    task: str
    """Registered task name (see `mvp tasks`)."""
    episodes: int
    """Episodes the folder should hold (a folder with some gets only the missing ones)."""
    out: str
    """Demo folder."""
    task_version: int = -1
    """Rule version of the task (-1: the benchmark's)."""
    task_options: tuple[str, ...] = ()
    """Task options as KEY=VALUE (see `mvp tasks --options`)."""
    pixels: bool = True
    """Record wrist-camera images (`--no-pixels`: proprio and oracle state only)."""
    image_size: int = IMAGE_SIZE
    """Wrist-camera image side."""
    num_envs: int = 16
    """Envs stepped together: one shard per batch."""
    seed: int = 0
    """Shard k is reset with seed + k."""
    expert: str = ""
    """An oracle-state PPO run folder (`mvp train --obs state`) of the same task, version and
    options, whose mean action demonstrates instead of the scripted solver ('': the solver)."""
    progress: bool = True

    def __post_init__(self) -> None:
        check_numbers(self, positive=("episodes", "image_size", "num_envs"))


def main_collect(cfg: DemosConfig) -> None:
    from mvp.imitation.demos import collect

    result = collect(
        cfg.task,
        cfg.episodes,
        cfg.out,
        version=None if cfg.task_version == -1 else cfg.task_version,
        options=cfg.task_options,
        pixels=cfg.pixels,
        image_size=cfg.image_size,
        num_envs=cfg.num_envs,
        seed=cfg.seed,
        progress=cfg.progress,
        expert=cfg.expert or None,
    )
    print(
        f"{result['task']}: {cfg.out} holds {result['episodes']} episodes; collected "
        f"{result['collected']} now ({result['successes']} successful) in "
        f"{result['seconds']:.0f} s"
    )


def main_train(cfg: BCConfig) -> None:
    from mvp.imitation.bc import train

    print(json.dumps(train(cfg), indent=2))


@dataclass
class BCEvalConfig(EvalConfig):
    """Evaluate a behaviour-cloning run in closed loop (as `mvp eval`: mean actions, Wilson
    interval, the task's criteria, a video; `--variants` and `--task-options` as there)."""


def main_eval_bc(cfg: BCEvalConfig) -> None:
    main_eval(cfg)
