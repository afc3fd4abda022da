"""A PPO run's configuration (`mvp train`'s flags) and the task it names."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from mvp.encoders.settings import EncoderSettings
from mvp.envs.core import IMAGE_SIZE
from mvp.envs.tasks import VERSION, Task, make_task, parse_task_options
from mvp.rl.ppo import PPOConfig
from mvp.rl.presets import preset_iterations, preset_learning_rate, preset_normalize_value
from mvp.rl.records import config_version
from mvp.runs.checkpoint import CheckpointError
from mvp.runs.checks import check_numbers


@dataclass
class TrainConfig(EncoderSettings):
    """Train a PPO controller on a PixMC task."""

    task: str = "FrankaReach"
    """Registered task name (see `mvp tasks`)."""
    task_version: int = VERSION
    """Version of the task's rules (docs/tasks.md, "Versions"): 1, the benchmark; 0, the first
    draft's, for comparison. Part of the run's identity: `--resume`, `--init-from` and `mvp eval`
    keep a run under its own version."""
    task_options: tuple[str, ...] = ()
    """Task options as KEY=VALUE (see `mvp tasks`), e.g. `object=sphere distractor=colour` for
    Pick, `pull=false` to drop one of version 1's rules; none: the benchmark task."""
    obs: Literal["state", "pixels"] = "state"
    """Observation: oracle `state`, or `pixels` through a frozen encoder."""
    num_envs: int = 256
    """Envs per process (rank)."""
    iterations: int = 0
    """PPO iterations; 0 takes the task preset (Reach 500, Cabinet 1000, Pick/Move 2000)."""
    learning_rate: float = 0.0
    """Initial learning rate; 0 takes the task preset."""
    seed: int = 0
    """Seed of the networks, the PPO minibatches and (plus the rank) the envs."""
    device: str = "cpu"
    """Torch device of the networks (`cuda` uses the rank's local GPU)."""
    run_dir: str = ""
    """Run folder; default runs/<task>-v<version>-<obs>-s<seed>-<time>."""
    resume: str = ""
    """A run folder to continue from its last checkpoint (its config is reused)."""
    init_from: str = ""
    """A run folder whose last checkpoint starts this new run: its networks (with their
    normalisers) and Adam's moments, for training on with a new budget or learning rate. The
    iteration count, the learning-rate schedule, the envs and the logs start afresh; the task and
    observation must match; env steps count on from the source's (the policy's experience), so the
    curves continue its, and the logged success, return and criteria start from the source's last
    episode windows (the same policy's episodes) until this run's own episodes replace them. Not
    --resume, which continues the same run."""
    checkpoint_every: int = 25
    """Iterations between checkpoints (one is always written at the end)."""
    tensorboard: bool = True
    """Also log to TensorBoard (run_dir/tb)."""
    progress: bool = True
    """Show a progress bar with ETA."""
    image_size: int = IMAGE_SIZE
    """Wrist-camera image side for `--obs pixels`."""
    visual: str = "fast"
    """Visual mode of the env (`fast` or `full`)."""
    renderer: Literal["mujoco", "batch", "auto"] | None = None
    """How the wrist frames are drawn: `mujoco` (MuJoCo's renderer, a frame at a time) or
    `batch` (every env of a render process in one pass through EGL: the same pixels but for
    rare edge pixels, faster; docs/benchmarks.md) or `auto` (`batch` where it can draw the
    scene, else `mujoco`); unset: `mujoco`, or on `--resume` the run's own. Pixels only; the one
    used is in the run's summary."""
    unfreeze: bool = False
    """Train the encoder end to end with the policy (the paper's ablation; pixels only). The
    rollout then stores uint8 images (T x N x 3 x H x W bytes: 1.2 GB for 256 envs at 224 px)
    instead of features, and each PPO minibatch runs the ViT forward and backward, keeping its
    activations (docs/benchmarks.md has measured figures)."""
    rollout_threads: int = 1
    """torch threads for the policy's forward passes in the rollout on a CPU (0: torch's
    default). One: a batch of num_envs through small MLPs is slower on two threads than on one,
    and the env's own worker threads need the cores (docs/benchmarks.md). The frozen encoder and
    the update keep torch's default."""
    success_window: int = 0
    """Success rate = mean over this many most recent finished episodes (0: num_envs)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.ppo.normalize_value is None:  # the preset's, chosen once, kept in the config
            value = preset_normalize_value(self.task, self.task_version)
            self.ppo = dataclasses.replace(self.ppo, normalize_value=value)
        check_numbers(
            self,
            positive=("num_envs", "checkpoint_every", "image_size"),
            non_negative=("iterations", "learning_rate", "success_window", "rollout_threads"),
        )
        if self.unfreeze and self.encoder_compile:
            raise ValueError(
                "--encoder-compile folds the frozen encoder's weights into its graph, and "
                "--unfreeze trains them: choose one"
            )

    @property
    def total_iterations(self) -> int:
        return self.iterations or preset_iterations(self.task)

    @property
    def lr(self) -> float:
        return self.learning_rate or preset_learning_rate(self.task)


def config_from_dict(d: dict[str, Any], where: str = "the run") -> TrainConfig:
    """A stored run config (config.json, a checkpoint's, a record's) as a TrainConfig; one of
    an earlier mvp (no task version, settings since removed) is refused clearly."""
    config_version(d, where)
    d = dict(d)
    ppo = dict(d.pop("ppo", {}))
    if "hidden" in ppo:
        ppo["hidden"] = tuple(ppo["hidden"])
    d["task_options"] = tuple(d.get("task_options", ()))
    try:
        return TrainConfig(**d, ppo=PPOConfig(**ppo))
    except TypeError as err:
        raise CheckpointError(
            f"{where}: its config has settings this mvp does not know ({err}); it was written "
            "by an earlier mvp: train the run afresh"
        ) from err


def run_task(cfg: TrainConfig) -> Task:
    """The task of a run: its name under its rule version, with its options."""
    options = parse_task_options(cfg.task, cfg.task_options)
    return make_task(cfg.task, cfg.task_version, **options)


def obs_keys(cfg: TrainConfig) -> tuple[str, ...]:
    """What the env must return for `cfg.obs` (and an asymmetric critic: the state)."""
    if cfg.obs == "state":
        return ("state",)
    return (
        ("pixels", "proprio", "state") if cfg.ppo.critic_obs == "state" else ("pixels", "proprio")
    )
