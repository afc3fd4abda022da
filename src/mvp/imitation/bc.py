"""Behaviour cloning on frozen features: the imitation track's policy, its training and its
evaluation (shared with PPO's: mvp.rl.evaluate).

The policy has PPO's pixel input layers (docs/encoders.md: the frozen encoder's CLS token, a
trainable LayerNorm initialised from the ViT's final norm and Linear(D → 128); proprio through
Linear(→ 128)) and an MLP head to the action (PPO's actor sizes); `--obs state` puts the oracle
state, standardised by the training set's mean and standard deviation, in their place: the
ceiling on the same demonstrations. Loss: MSE on the actions, or (`--loss gaussian`) the
negative log-likelihood of a Gaussian with a learned state-independent standard deviation;
evaluation acts with the mean.

The frozen features are computed once per frame and cached beside the demos, in
`DEMOS/features/<weights sha256, 16 hex>-<dtype>-<size>px[-<readout>]/<shard>.<uid>.npy`:
another encoder, other weights under the same name, another precision or a re-collected shard
gets its own file, and a cached file is reused only for the exact weights and shard.

Validation: the last `val_episodes` successful episodes of the folder are held out (the same for
every demo count), training takes the first `episodes` of the others; the validation loss is
logged every `eval_every` steps.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from mvp.encoders.identity import (
    encoder_identity,
    random_encoder_weights,
    restore_and_check_encoder,
)
from mvp.encoders.settings import EncoderSettings
from mvp.envs import make_task
from mvp.files import write_atomic
from mvp.imitation.demos import DemoError, DemoSet, read_demos, shard_frames
from mvp.machine import machine_info
from mvp.rl.evaluate import Actor, TaskSetup, register_actor_kind, test_options
from mvp.rl.networks import StateInput, mlp
from mvp.rl.pixel_input import PixelInput
from mvp.runs.checkpoint import CheckpointError, save_checkpoint
from mvp.runs.checks import check_numbers
from mvp.runs.errors import NonFiniteLossError
from mvp.runs.folder import (
    CHECKPOINT,
    SUMMARY,
    check_new_run_dir,
    default_run_dir,
    progress_bar,
    torch_threads,
    write_json,
)
from mvp.runs.lock import FolderLock
from mvp.runs.metrics import MetricsLog


@dataclass
class BCConfig(EncoderSettings):
    """Train a behaviour-cloning policy on demonstrations (`mvp demos collect`). The encoder's
    precision, as it resolves, is part of the feature cache's key."""

    demos: str
    """Demo folder (`mvp demos collect --out DIR`)."""
    obs: Literal["pixels", "state"] = "pixels"
    """`pixels` through a frozen encoder (plus proprio), or the oracle `state` (the ceiling)."""
    episodes: int = 0
    """Successful demonstrations to train on, the folder's first (0: all but the held-out)."""
    val_episodes: int = 5
    """Successful demonstrations held out for the validation loss (the folder's last)."""
    include_failed: bool = False
    """Also train on the failed episodes (excluded by default)."""
    steps: int = 3000
    """Gradient steps."""
    batch_size: int = 256
    learning_rate: float = 1e-3
    """Adam's learning rate, decayed to 0 by a cosine schedule."""
    weight_decay: float = 0.0
    hidden: tuple[int, ...] = (256, 128, 64)
    """Head MLP sizes (PPO's actor)."""
    loss: Literal["mse", "gaussian"] = "mse"
    seed: int = 0
    run_dir: str = ""
    """Run folder; default runs/bc-<task>-v<version>-<obs>-s<seed>-<time>."""
    eval_every: int = 250
    """Steps between validation losses, log rows and checkpoints (one is written at the end)."""
    tensorboard: bool = True
    progress: bool = True
    threads: int = 0
    """torch threads (0: torch's default)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_numbers(
            self,
            positive=("steps", "batch_size", "learning_rate", "eval_every"),
            non_negative=("episodes", "val_episodes", "weight_decay", "threads"),
        )
        self.check_encoder_obs(self.obs)
        if self.demos and os.path.exists(self.demos):
            self.demos = os.path.abspath(self.demos)
        if not self.hidden or any(h <= 0 for h in self.hidden):
            raise ValueError(f"--hidden must be positive layer sizes, got {self.hidden!r}")


class BCPolicy(nn.Module):
    """Input layers (PPO's: PixelInput or StateInput) → MLP → action mean; a log-std with
    `gaussian`."""

    def __init__(
        self,
        input_module: nn.Module,
        action_dim: int,
        hidden: Sequence[int],
        gaussian: bool,
    ):
        super().__init__()

        self.input = input_module
        self.head = mlp(input_module.out_dim, hidden, action_dim, out_gain=0.01)
        self.log_std = nn.Parameter(torch.zeros(action_dim)) if gaussian else None

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.head(self.input(obs))

    def loss(self, obs: dict[str, torch.Tensor], actions: torch.Tensor) -> torch.Tensor:
        mean = self(obs)
        if self.log_std is None:
            return (mean - actions).pow(2).sum(-1).mean()
        dist = torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))
        return -dist.log_prob(actions).sum(-1).mean()


def build_policy(
    cfg: BCConfig, proprio_dim: int, state_dim: int, action_dim: int, image_size: int
) -> tuple[BCPolicy, Any]:
    """The policy for `cfg.obs` and the frozen encoder for `image_size` images (None for
    state)."""

    gaussian = cfg.loss == "gaussian"
    if cfg.obs == "state":
        with torch_threads(1):  # orthogonal init: the same networks whatever the thread count
            torch.manual_seed(cfg.seed)
            return BCPolicy(
                StateInput(state_dim, normalize=True), action_dim, cfg.hidden, gaussian
            ), None
    encoder = _load_encoder(cfg, image_size)

    with torch_threads(1):
        torch.manual_seed(cfg.seed)
        policy = BCPolicy(
            PixelInput.from_encoder(encoder, proprio_dim), action_dim, cfg.hidden, gaussian
        )
    return policy, encoder


def _load_encoder(cfg: BCConfig, image_size: int) -> Any:
    try:
        return cfg.load_encoder(image_size, cfg.seed)
    except ValueError as err:
        raise DemoError(
            f"--encoder {cfg.encoder} cannot take these demos' images: {err}; collect demos at "
            "an image size it takes (`mvp demos collect --image-size`)"
        ) from err


def encoder_key(encoder: Any, image_size: int) -> str:
    """The feature cache's folder name for an encoder (see the module docstring): its weights'
    hash and the precision it computes in (`auto` resolved, so that a cache made under bf16 is
    not read by an fp32 run on other hardware), and its readout where it is not the CLS token."""
    key = f"{encoder.fingerprint()[:16]}-{encoder.precision}-{image_size}px"
    readout = getattr(encoder, "readout", "cls")
    return key if readout == "cls" else f"{key}-{readout}"  # MVP's CLS token: the old key


@torch.no_grad()
def cached_features(demos: DemoSet, encoder: Any) -> list[np.ndarray]:
    """(T, D) float32 frozen features of every episode, from the cache or computed (and cached)."""

    folder = os.path.join(demos.folder, "features", encoder_key(encoder, demos.image_size))
    features: list[np.ndarray] = []
    k = 0
    for shard in demos.shards:
        name = f"{os.path.basename(shard['path'])}.{shard['uid']}.npy"
        path = os.path.join(folder, name)
        lengths = [len(e.actions) for e in demos.episodes[k : k + shard["episodes"]]]
        if os.path.isfile(path):
            flat = np.load(path)
        else:  # the shard's frames, read from its file only now that they are needed
            frames = np.concatenate(shard_frames(shard["path"]))  # (T, H, W, 3)
            # the encoder runs them in its device's chunks (mvp.encoders.frozen.DEFAULT_CHUNK)
            x = torch.from_numpy(frames).permute(0, 3, 1, 2).contiguous()
            flat = encoder(x).float().numpy()
            write_atomic(path, lambda f, flat=flat: np.save(f, flat))
        if len(flat) != sum(lengths):
            raise DemoError(f"{path} does not match its shard ({len(flat)} frames); delete it")
        features.extend(np.split(flat, np.cumsum(lengths)[:-1]))
        k += shard["episodes"]
    return features


def split_episodes(demos: DemoSet, cfg: BCConfig) -> tuple[list[int], list[int]]:
    """(train, validation) episode indices (see the module docstring)."""
    good = [i for i, e in enumerate(demos.episodes) if e.success]
    failed = [i for i, e in enumerate(demos.episodes) if not e.success]
    if len(good) <= cfg.val_episodes:
        raise DemoError(
            f"{demos.folder} holds {len(good)} successful episodes: none left to train on after "
            f"{cfg.val_episodes} held out (--val-episodes); collect more with `mvp demos collect`"
        )
    val = good[len(good) - cfg.val_episodes :] if cfg.val_episodes else []
    pool = good[: len(good) - cfg.val_episodes]
    if cfg.episodes > len(pool):
        raise DemoError(
            f"--episodes {cfg.episodes}: {demos.folder} holds {len(pool)} successful episodes "
            f"besides the {cfg.val_episodes} held out; collect at least "
            f"{cfg.episodes + cfg.val_episodes} successful ones (`mvp demos collect --episodes`)"
        )
    train = pool[: cfg.episodes] if cfg.episodes else pool
    if cfg.include_failed:
        train = sorted(train + failed)
    return train, val


def _tensors(demos: DemoSet, ids: list[int], features: list[np.ndarray] | None, obs: str) -> dict:
    eps = [demos.episodes[i] for i in ids]
    out: dict[str, torch.Tensor] = {
        "actions": torch.from_numpy(np.concatenate([e.actions for e in eps]))
    }
    if obs == "state":
        out["state"] = torch.from_numpy(np.concatenate([e.obs["state"] for e in eps]))
    else:
        assert features is not None
        out["features"] = torch.from_numpy(np.concatenate([features[i] for i in ids]))
        out["proprio"] = torch.from_numpy(np.concatenate([e.obs["proprio"] for e in eps]))
    return out


def train(cfg: BCConfig) -> dict[str, Any]:
    """Train a BC policy; writes the run folder (config, metrics, checkpoint, summary)."""

    # The frames stay on disk: the feature cache reads a shard's frames only to encode them.
    demos = read_demos(cfg.demos, keys=("state",) if cfg.obs == "state" else ("proprio",))
    if cfg.obs == "pixels" and demos.image_size is None:
        raise DemoError(
            f"{cfg.demos} holds no wrist-camera images (obs/wrist_image: collected with "
            "--no-pixels); train with --obs state, or collect pixel demos"
        )
    run_dir = cfg.run_dir or default_run_dir(
        f"bc-{demos.task}-v{demos.task_version}-{cfg.obs}-s{cfg.seed}"
    )
    lock = FolderLock(run_dir, "mvp bc train")  # one writer per run folder
    check_new_run_dir(run_dir, resume_flag=None)  # (a BC run is short: it has no --resume)
    start = time.perf_counter()
    train_ids, val_ids = split_episodes(demos, cfg)
    task = make_task(demos.task, demos.task_version)
    robot = task.robot
    proprio_dim = 2 * robot.dof
    state_dim = proprio_dim + task.feature_dim
    with torch_threads(cfg.threads):
        size = demos.image_size or 64  # state demos have none; a state env renders no images
        policy, encoder = build_policy(cfg, proprio_dim, state_dim, robot.action_dim, size)
        features = None
        identity = weights = None
        if encoder is not None:
            features = cached_features(demos, encoder)
            identity = encoder_identity(encoder)
            weights = random_encoder_weights(encoder)
        data = _tensors(demos, train_ids, features, cfg.obs)
        val = _tensors(demos, val_ids, features, cfg.obs) if val_ids else None
        if cfg.obs == "state":
            policy.input.norm.update(data["state"])
        os.makedirs(run_dir, exist_ok=True)
        write_json(run_dir, "config.json", cfg)
        setup = {
            "task": demos.task,
            "task_version": demos.task_version,
            "task_options": list(demos.task_options),
            "image_size": size,
            "visual": "fast",
        }
        demos_info = {
            "folder": demos.folder,
            "shards": [
                {"name": os.path.basename(s["path"]), "uid": s["uid"]} for s in demos.shards
            ],
            "train_episodes": len(train_ids),
            "val_episodes": len(val_ids),
            "train_frames": len(data["actions"]),
        }
        result = _fit(cfg, policy, data, val, run_dir, setup, demos_info, identity, weights)
    summary = {
        **result,
        "task": f"{demos.task}-v{demos.task_version}",
        "obs": cfg.obs,
        "encoder": cfg.encoder or None,
        **demos_info,
        "seconds": time.perf_counter() - start,
        "machine": machine_info(encoder_precision=None if encoder is None else encoder.precision),
    }
    write_json(run_dir, SUMMARY, summary)
    lock.release()
    return {**summary, "run_dir": run_dir}


def _fit(
    cfg: BCConfig,
    policy: BCPolicy,
    data: dict[str, torch.Tensor],
    val: dict[str, torch.Tensor] | None,
    run_dir: str,
    setup: dict[str, Any],
    demos_info: dict[str, Any],
    identity: dict[str, Any] | None,
    encoder_weights: dict[str, torch.Tensor] | None = None,
) -> dict[str, Any]:
    params = [p for p in policy.parameters() if p.requires_grad]
    # fused: one kernel per step for all parameters (about 17 % faster steps on 2 CPU cores)
    opt = torch.optim.AdamW(params, lr=cfg.learning_rate, weight_decay=cfg.weight_decay, fused=True)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: 0.5 * (1 + math.cos(math.pi * min(s, cfg.steps) / cfg.steps))
    )
    n = len(data["actions"])
    g = torch.Generator().manual_seed(cfg.seed)
    log = MetricsLog(run_dir, "step", "step", cfg.tensorboard)
    bar = progress_bar(cfg.progress, cfg.steps, 0, "step", f"bc {setup['task']}")
    obs_keys = [k for k in data if k != "actions"]
    running, row = [], {}
    try:
        for step in range(1, cfg.steps + 1):
            idx = torch.randint(0, n, (min(cfg.batch_size, n),), generator=g)
            loss = policy.loss({k: data[k][idx] for k in obs_keys}, data["actions"][idx])
            if not torch.isfinite(loss):
                raise NonFiniteLossError(
                    f"the BC loss is {loss.item()} at step {step}: lower --learning-rate, or "
                    "check the demos for non-finite actions or observations"
                )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            running.append(loss.item())
            if bar is not None:
                bar.update(1)
            if step % cfg.eval_every == 0 or step == cfg.steps:
                row = {
                    "step": step,
                    "train_loss": float(np.mean(running)),
                    "learning_rate": sched.get_last_lr()[0],
                }
                running = []
                if val is not None:
                    row["val_loss"] = _val_loss(policy, val, obs_keys)
                    row["val_action_mse"] = _val_mse(policy, val, obs_keys)
                log.log(row)
                payload = {
                    "model": policy.state_dict(),
                    "config": dataclasses.asdict(cfg),
                    "setup": setup,
                    "demos": demos_info,
                    "encoder": identity,
                    "encoder_weights": encoder_weights,
                    "step": step,
                }
                save_checkpoint(os.path.join(run_dir, CHECKPOINT), payload, "bc")
    finally:
        log.close()
        if bar is not None:
            bar.close()
    return {"steps": cfg.steps, **{k: v for k, v in row.items() if k != "step"}}


@torch.no_grad()
def _val_loss(policy: BCPolicy, val: dict, keys: list[str]) -> float:
    return float(policy.loss({k: val[k] for k in keys}, val["actions"]))


@torch.no_grad()
def _val_mse(policy: BCPolicy, val: dict, keys: list[str]) -> float:
    return float((policy({k: val[k] for k in keys}) - val["actions"]).pow(2).mean())


def bc_config(ckpt: dict[str, Any]) -> BCConfig:
    """A BC checkpoint's config (the demos folder need not exist any more)."""
    return BCConfig(**{**ckpt["config"], "hidden": tuple(ckpt["config"]["hidden"])})


def bc_setup(ckpt: dict[str, Any]) -> TaskSetup:
    """The env a BC run trained on (its checkpoint's `setup`)."""
    setup = ckpt["setup"]
    return TaskSetup(**{**setup, "task_options": tuple(setup["task_options"])})


def bc_actor(
    ckpt: dict[str, Any],
    num_envs: int,
    seed: int,
    options: Sequence[str],
    renderer: str | None = None,
) -> Actor:
    """A BC run's policy as an evaluation Actor (mvp.rl.evaluate): the action mean, clipped;
    its frames drawn by `renderer` (None: the run's own)."""
    cfg = bc_config(ckpt)
    setup = bc_setup(ckpt)
    if renderer:
        setup = dataclasses.replace(setup, renderer=renderer)
    extra = test_options(setup, options)
    obs = ("state",) if cfg.obs == "state" else ("pixels", "proprio")
    env = setup.make_env(num_envs, seed, obs, extra)
    try:
        robot = env.robot
        policy, encoder = build_policy(
            cfg, env.proprio_dim, env.state_dim, robot.action_dim, setup.image_size
        )
        if encoder is not None:
            restore_and_check_encoder(ckpt, encoder, cfg)
        try:
            policy.load_state_dict(ckpt["model"])
        except RuntimeError as err:
            raise CheckpointError(
                f"checkpoint does not fit the {setup.task} BC policy: {err}"
            ) from err
    except BaseException:
        env.close()
        raise
    policy.eval()

    def act(o: dict[str, torch.Tensor], deterministic: bool) -> torch.Tensor:
        if cfg.obs == "state":
            x = {"state": o["state"].float()}
        else:
            x = {"features": encoder(o["pixels"]), "proprio": o["proprio"].float()}
        mean = policy(x)
        if not deterministic and policy.log_std is not None:
            mean = mean + policy.log_std.exp() * torch.randn_like(mean)
        return mean.clamp(-1.0, 1.0)

    progress = {"step": int(ckpt["step"]), "demos": int(ckpt["demos"]["train_episodes"])}
    return Actor(setup, env, act, progress, None if encoder is None else encoder.precision)


register_actor_kind("bc", bc_setup, bc_actor)
