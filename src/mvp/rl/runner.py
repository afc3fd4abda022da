"""The PPO training loop: rollouts, updates, logging, checkpoints, resume; and evaluation."""

from __future__ import annotations

import collections
import contextlib
import csv
import dataclasses
import io
import json
import math
import os
import random
import time
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np
import torch

from mvp.envs import EpisodeQuota, PixMCEnv
from mvp.envs.tasks import VERSION, Task, make_task, parse_task_options
from mvp.files import write_text_atomic
from mvp.rl.checkpoint import CheckpointError, load_checkpoint, save_checkpoint, to_numpy
from mvp.rl.distributed import (
    Dist,
    all_mean_dict,
    broadcast_parameters,
    init_distributed,
)
from mvp.rl.gae import compute_gae
from mvp.rl.networks import ActorCritic, StateInput
from mvp.rl.ppo import PPO, NonFiniteLossError, PPOConfig
from mvp.rl.presets import preset_iterations, preset_learning_rate
from mvp.rl.records import migrate_config
from mvp.rl.storage import RolloutStorage

CHECKPOINT = "checkpoint.pt"


@dataclass
class TrainConfig:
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
    image_size: int = 64
    """Wrist-camera image side for `--obs pixels`."""
    visual: str = "fast"
    """Visual mode of the env (`fast` or `full`)."""
    encoder: str = ""
    """Frozen encoder for `--obs pixels`: a registered name (`mvp encoders list`) or a checkpoint
    file (MVP .pth, MoCo-v3, our MAE .safetensors)."""
    encoder_path: str = ""
    """Local weights file of a registered encoder name (else $MVP_WEIGHTS_DIR, else the hub)."""
    encoder_random: bool = False
    """Keep --encoder's architecture but initialise it at random (seeded by --seed): the paper's
    random-weights ablation, e.g. for our own MAE's architecture."""
    encoder_dtype: str = "auto"
    """Frozen-encoder precision: `auto` (bf16 where the hardware has it), `fp32` or `bf16`."""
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

    @property
    def total_iterations(self) -> int:
        return self.iterations or preset_iterations(self.task)

    @property
    def lr(self) -> float:
        return self.learning_rate or preset_learning_rate(self.task)


def _config_from_dict(d: dict[str, Any]) -> TrainConfig:
    d = migrate_config(d)
    ppo = dict(d.pop("ppo", {}))
    if "hidden" in ppo:
        ppo["hidden"] = tuple(ppo["hidden"])
    return TrainConfig(**d, ppo=PPOConfig(**ppo))


def run_task(cfg: TrainConfig) -> Task:
    """The task of a run: its name under its rule version, with its options."""
    options = parse_task_options(cfg.task, cfg.task_options)
    return make_task(cfg.task, cfg.task_version, **options)


def build_model(
    cfg: TrainConfig, env: PixMCEnv, device: torch.device | str = "cpu"
) -> tuple[ActorCritic, torch.nn.Module | None]:
    """The actor-critic for `cfg.obs`, and the encoder for pixels (None for state).

    With pixels the frozen encoder is not part of the model: it runs once per env step and the
    rollout stores its features (spec section 4); the model starts at the trainable LayerNorm.
    With `unfreeze` the encoder is the model's first layer, trained with it, and the rollout
    stores images.
    """
    hidden, std, norm_value = cfg.ppo.hidden, cfg.ppo.init_std, cfg.ppo.normalize_value
    if cfg.obs == "state":
        for flag, on in (("--unfreeze", cfg.unfreeze), ("--encoder-random", cfg.encoder_random)):
            if on:
                raise ValueError(f"{flag} is about the pixel encoder: it needs --obs pixels")
        state_input = StateInput(env.state_dim, normalize=cfg.ppo.normalize_obs)
        return ActorCritic(state_input, env.action_dim, hidden, std, norm_value).to(device), None
    if cfg.ppo.normalize_obs:
        raise ValueError(
            "--ppo.normalize-obs standardises the oracle state: it needs --obs state (the pixel "
            "features go through their own trainable LayerNorm)"
        )
    if not cfg.encoder:
        raise ValueError("--obs pixels needs --encoder NAME_OR_PATH (see `mvp encoders list`)")
    from mvp.encoders import EncoderPixelInput, PixelInput, load_encoder

    encoder = load_encoder(
        cfg.encoder,
        image_size=cfg.image_size,
        path=cfg.encoder_path or None,
        dtype=cfg.encoder_dtype,
        device=device,
        seed=cfg.seed,
        random_weights=cfg.encoder_random,
    )
    if cfg.unfreeze:
        pixel_input = EncoderPixelInput(encoder, env.proprio_dim)
    else:
        pixel_input = PixelInput.from_encoder(encoder, env.proprio_dim)
    return ActorCritic(pixel_input, env.action_dim, hidden, std, norm_value).to(device), encoder


def make_run_env(cfg: TrainConfig, num_envs: int, seed: int, device: Any = "cpu") -> PixMCEnv:
    """The env of a run: its task with its options, its observations, image size and visuals."""
    return PixMCEnv(
        run_task(cfg),
        num_envs,
        obs=obs_keys(cfg),
        image_size=cfg.image_size,
        device=device,
        seed=seed,
        visual=cfg.visual,
    )


def obs_keys(cfg: TrainConfig) -> tuple[str, ...]:
    """What the env must return for `cfg.obs`."""
    return ("state",) if cfg.obs == "state" else ("pixels", "proprio")


@contextlib.contextmanager
def torch_threads(n: int):
    """Run the block with `n` torch intra-op threads (0: as they are)."""
    old = torch.get_num_threads()
    if n <= 0 or n == old:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def encoder_identity(encoder: Any) -> dict[str, Any] | None:
    """What a checkpoint records of its encoder: name, source, weights hash, trained or not."""
    if encoder is None:
        return None
    report = encoder.load_report
    return {
        "name": encoder.name,
        "source": report.source if report else "",
        "sha256": encoder.fingerprint(),
        "trained": encoder.trainable,
    }


def check_encoder(
    saved: dict[str, Any] | None, current: dict[str, Any] | None, cfg: TrainConfig
) -> None:
    """Refuse a frozen encoder whose weights differ from those the policy was trained on.

    `saved` and `current` are `encoder_identity` records (the checkpoint's, the rebuilt
    encoder's). A moved or rewritten weights file, a changed hub file or timm init would
    otherwise give a policy features it has never seen. Unfrozen encoders are restored from the
    checkpoint.
    """
    if saved is None or current is None or saved["trained"]:
        return
    now = current["sha256"]
    if now != saved["sha256"]:
        raise CheckpointError(
            f"--encoder {cfg.encoder!r} now loads other weights (sha256 {now[:12]}) than the "
            f"policy was trained on ({saved['name']} from {saved['source']}, sha256 "
            f"{saved['sha256'][:12]}); point --encoder / --encoder-path at the original file"
        )


def model_obs(
    obs: dict[str, torch.Tensor], encoder: torch.nn.Module | None
) -> dict[str, torch.Tensor]:
    """The env's observation as the model's input: frozen features replace the pixels."""
    if encoder is None:
        return {"state": obs["state"].float()}
    if encoder.trainable:  # --unfreeze: the model runs the encoder itself
        return {"pixels": obs["pixels"], "proprio": obs["proprio"].float()}
    return {"features": encoder(obs["pixels"]), "proprio": obs["proprio"].float()}


class Logger:
    """metrics.jsonl and metrics.csv in the run folder, and TensorBoard when available.

    `resume_from` (a resumed run's checkpoint iteration and env steps): rows logged after the
    checkpoint by the killed run are dropped, since the resumed run logs those iterations again.
    """

    def __init__(self, run_dir: str, tensorboard: bool, resume_from: tuple[int, int] | None = None):
        if resume_from is not None:
            _drop_rows_after(run_dir, resume_from[0])
        self.jsonl = open(os.path.join(run_dir, "metrics.jsonl"), "a")  # noqa: SIM115  (closed in close())
        self.csv_path = os.path.join(run_dir, "metrics.csv")
        self.csv_fields: list[str] | None = None
        self.tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter

                purge = None if resume_from is None else resume_from[1] + 1
                self.tb = SummaryWriter(os.path.join(run_dir, "tb"), purge_step=purge)
            except ImportError:
                self.tb = None

    def log(self, row: dict[str, float]) -> None:
        self.jsonl.write(json.dumps(row) + "\n")
        self.jsonl.flush()
        new = not os.path.exists(self.csv_path) or os.path.getsize(self.csv_path) == 0
        if self.csv_fields is None:
            # A resumed run keeps the columns of the file it appends to (metrics.jsonl has all).
            self.csv_fields = list(row) if new else _csv_header(self.csv_path)
        with open(self.csv_path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.csv_fields, extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerow(row)
        if self.tb is not None:
            for k, v in row.items():
                if k != "iteration":
                    self.tb.add_scalar(k, v, int(row["env_steps"]))

    def close(self) -> None:
        self.jsonl.close()
        if self.tb is not None:
            self.tb.close()


def _mean(values: collections.deque) -> float:
    """Mean of the window's episodes; 0 before any episode ended."""
    return float(np.mean(values)) if values else 0.0


def _csv_header(path: str) -> list[str]:
    with open(path, newline="") as f:
        return next(csv.reader(f))


def _drop_rows_after(run_dir: str, iteration: int) -> None:
    """Keep only the metrics rows of iterations <= `iteration` (rewritten atomically)."""
    jsonl_path = os.path.join(run_dir, "metrics.jsonl")
    if os.path.exists(jsonl_path):
        with open(jsonl_path) as f:
            lines = [line for line in f if line.strip()]
        kept = [line for line in lines if json.loads(line)["iteration"] <= iteration]
        if len(kept) < len(lines):
            write_text_atomic(jsonl_path, "".join(kept))
    csv_path = os.path.join(run_dir, "metrics.csv")
    if os.path.exists(csv_path):
        with open(csv_path, newline="") as f:
            rows = list(csv.reader(f))
        if len(rows) > 1:
            column = rows[0].index("iteration")
            kept_rows = [rows[0]] + [r for r in rows[1:] if int(r[column]) <= iteration]
            if len(kept_rows) < len(rows):
                buffer = io.StringIO()
                csv.writer(buffer).writerows(kept_rows)
                write_text_atomic(csv_path, buffer.getvalue())


class Runner:
    """One rank of PPO training; rank 0 writes logs and checkpoints."""

    def __init__(self, cfg: TrainConfig):
        checkpoint = None
        if cfg.resume:
            checkpoint = load_checkpoint(os.path.join(cfg.resume, CHECKPOINT), "ppo")
            resumed = _config_from_dict(checkpoint["config"])
            cfg = dataclasses.replace(
                resumed, resume=cfg.resume, run_dir=cfg.resume, progress=cfg.progress
            )
        self.dist: Dist = init_distributed(cfg.device)
        device = cfg.device
        if device.startswith("cuda") and self.dist.world_size > 1:
            device = f"cuda:{self.dist.local_rank}"
        self.device = torch.device(device)
        cfg.ppo = dataclasses.replace(cfg.ppo, learning_rate=cfg.lr)
        if not cfg.run_dir:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            name = f"{cfg.task}-v{cfg.task_version}-{cfg.obs}-s{cfg.seed}-{stamp}"
            cfg.run_dir = os.path.join("runs", name)
        self.cfg = cfg
        # --init-from's checkpoint, read before any env is built (as --resume's is): a missing or
        # unreadable file, or the run's own folder, fails at once.
        source = self._read_init_source(cfg) if checkpoint is None and cfg.init_from else None

        if cfg.obs == "pixels":
            # Import timm (and through it triton) before the env starts its render threads: a
            # first import of triton beside live EGL threads has crashed the process.
            import mvp.encoders  # noqa: F401

        random.seed(cfg.seed)
        np.random.seed(cfg.seed)
        torch.manual_seed(cfg.seed)  # identical initial networks on every rank
        samples = cfg.ppo.num_steps * cfg.num_envs
        if samples // cfg.ppo.num_minibatches < 2:
            raise ValueError(
                f"{cfg.num_envs} envs x {cfg.ppo.num_steps} steps in {cfg.ppo.num_minibatches} "
                "minibatches leaves fewer than 2 samples per minibatch (advantages cannot be "
                "normalised); raise --num-envs or --ppo.num-steps, or lower --ppo.num-minibatches"
            )
        self.env = make_run_env(cfg, cfg.num_envs, cfg.seed + 10007 * self.dist.rank, self.device)
        try:
            self._setup(cfg, checkpoint, source)
        except BaseException:
            self.env.close()  # a refused checkpoint or model must not leave the env's threads
            raise

    def _setup(
        self, cfg: TrainConfig, checkpoint: dict[str, Any] | None, source: dict[str, Any] | None
    ) -> None:
        """All of __init__ after the env: model, PPO, storage, restored state, config.json."""
        self.model, self.encoder = build_model(cfg, self.env, self.device)
        self.encoder_identity = encoder_identity(self.encoder)
        broadcast_parameters(self.model)
        if self.dist.rank > 0:
            # Every rank built the same networks from one seed; from here on each draws its own
            # exploration noise (rank 0 keeps the single-process sequence).
            torch.manual_seed(cfg.seed + 10007 * self.dist.rank)
        self.ppo = PPO(self.model, cfg.ppo, cfg.total_iterations, seed=cfg.seed + self.dist.rank)
        self.obs = self.env.reset(seed=cfg.seed + 10007 * self.dist.rank)
        example = self._model_obs(self.obs)
        self.storage = RolloutStorage(
            cfg.ppo.num_steps,
            cfg.num_envs,
            {k: tuple(v.shape[1:]) for k, v in example.items()},
            self.env.action_dim,
            self.device,
            {k: v.dtype for k, v in example.items()},
        )
        window = cfg.success_window or cfg.num_envs
        self.episodes: dict[str, collections.deque] = {
            k: collections.deque(maxlen=window)
            for k in ("success", "return", "length", *self.env.criteria_names)
        }
        self.iteration = 0
        self.env_steps = 0
        self.train_time_s = 0.0  # training wall-clock over all sessions of a resumed run
        self.init_source: dict[str, Any] | None = None
        if checkpoint is not None:
            self._restore(checkpoint)
            self.init_source = checkpoint.get("init_from")
        elif source is not None:
            self._init_from(cfg.init_from, source)
        if self.dist.is_main:
            os.makedirs(cfg.run_dir, exist_ok=True)
            with open(os.path.join(cfg.run_dir, "config.json"), "w") as f:
                json.dump(dataclasses.asdict(cfg), f, indent=2)

    def _model_obs(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return model_obs(obs, self.encoder)

    # -- checkpoints ---------------------------------------------------------------------------
    def _rank_state(self) -> dict[str, Any]:
        """What each rank holds of its own: its generators, its envs, its episode windows."""
        numpy_state = np.random.get_state()
        return {
            "rng": {
                "torch": torch.get_rng_state(),
                # On a GPU the action noise comes from the device's generator.
                "cuda": torch.cuda.get_rng_state(self.device)
                if self.device.type == "cuda"
                else None,
                "ppo": self.ppo.generator.get_state(),
                "numpy": numpy_state[1],
                "numpy_position": [int(numpy_state[2]), int(numpy_state[3]), float(numpy_state[4])],
                "python": list(random.getstate()[1]),
            },
            "env": self.env.get_state(),
            "episodes": {k: list(v) for k, v in self.episodes.items()},
        }

    def _payload(self, ranks: list[dict[str, Any]] | None = None) -> dict[str, Any]:
        """The checkpoint: shared state, rank 0's own state at the top level (what a single
        process resumes from), and under `ranks` every rank's, when there are several."""
        payload = {
            "task": self.cfg.task,
            "task_version": self.cfg.task_version,
            "obs": self.cfg.obs,
            "config": dataclasses.asdict(self.cfg),
            "model": self.model.state_dict(),
            "encoder": self.encoder_identity,
            "optimizer": self.ppo.optimizer.state_dict(),
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "ppo_epoch": self.ppo.epoch,
            **(ranks[0] if ranks else self._rank_state()),
            "train_time_s": self.train_time_s,
            "init_from": self.init_source,
        }
        if ranks:  # only gathered when there are several
            payload["ranks"] = ranks
        return payload

    def save(self) -> None:
        """Write the checkpoint (rank 0). Under torchrun every rank calls it: each sends its own
        generators, envs and episode windows, so that a resume on as many ranks is exact."""
        ranks = None
        if self.dist.world_size > 1:
            ranks = [None] * self.dist.world_size
            torch.distributed.all_gather_object(ranks, self._rank_state())
        if self.dist.is_main:
            save_checkpoint(os.path.join(self.cfg.run_dir, CHECKPOINT), self._payload(ranks), "ppo")
        if ranks is not None:
            torch.distributed.barrier()  # no rank goes on before the file is whole

    def _load_networks(self, ckpt: dict[str, Any]) -> None:
        """The checkpoint's model and Adam state, after checking they belong to this run's setup."""
        if ckpt["task"] != self.cfg.task or ckpt["obs"] != self.cfg.obs:
            raise CheckpointError(
                f"checkpoint is for {ckpt['task']} ({ckpt['obs']}), "
                f"not {self.cfg.task} ({self.cfg.obs})"
            )
        version = migrate_config(ckpt["config"])["task_version"]
        if version != self.cfg.task_version:
            raise CheckpointError(
                f"checkpoint was trained under {ckpt['task']}-v{version}'s rules, and this run is "
                f"{self.cfg.task}-v{self.cfg.task_version}: a policy and its curves stay under one "
                f"version (start afresh, or pass --task-version {version} to train on under the "
                "checkpoint's rules)"
            )
        check_encoder(ckpt.get("encoder"), self.encoder_identity, self.cfg)
        try:
            self.model.load_state_dict(ckpt["model"])
        except RuntimeError as err:
            raise CheckpointError(f"checkpoint does not fit this model: {err}") from err
        self.ppo.optimizer.load_state_dict(ckpt["optimizer"])

    @staticmethod
    def _read_init_source(cfg: TrainConfig) -> dict[str, Any]:
        """The checkpoint of `cfg.init_from`, which must be another run's folder."""
        if os.path.realpath(cfg.init_from) == os.path.realpath(cfg.run_dir):
            raise ValueError(
                f"--init-from {cfg.init_from} is this run's own folder; give the new run another "
                "--run-dir (or continue that run with --resume)"
            )
        return load_checkpoint(os.path.join(cfg.init_from, CHECKPOINT), "ppo")

    def _init_from(self, run_dir: str, ckpt: dict[str, Any]) -> None:
        """Start this run from another run's checkpoint `ckpt`: its networks and Adam moments
        (see `init_from`)."""
        try:
            self._load_networks(ckpt)
        except CheckpointError as err:
            raise CheckpointError(f"--init-from {run_dir}: {err}") from err
        self.init_source = {
            "run": run_dir,
            "iteration": ckpt["iteration"],
            "env_steps": ckpt["env_steps"],
            "task_options": list(ckpt["config"].get("task_options", ())),
        }
        # The policy's experience: curves over env steps continue where the source's ended, and
        # until this run's first episodes end (a whole episode length) its windows report the
        # source's last episodes, of the same policy, not the 0 of an empty window.
        self.env_steps = ckpt["env_steps"]
        self._extend_episodes(ckpt["episodes"])

    def _extend_episodes(self, episodes: dict[str, list[float]]) -> None:
        """Append a checkpoint's episode windows to this run's (the keys this task logs)."""
        for k, v in episodes.items():
            if k in self.episodes:
                self.episodes[k].extend(v)

    def _restore(self, ckpt: dict[str, Any]) -> None:
        self._load_networks(ckpt)
        self.iteration, self.env_steps, self.ppo.epoch = (
            ckpt["iteration"],
            ckpt["env_steps"],
            ckpt["ppo_epoch"],
        )
        self.train_time_s = float(ckpt.get("train_time_s", 0.0))
        own = self._own_state(ckpt)
        if own is None:
            # Envs from reset, generators as seeded for this rank; rank 0's episode windows,
            # so that the logged rates do not drop to 0 until new episodes end.
            self._extend_episodes(ckpt["episodes"])
            return
        rng = own["rng"]
        torch.set_rng_state(rng["torch"])
        if self.device.type == "cuda" and rng.get("cuda") is not None:
            torch.cuda.set_rng_state(rng["cuda"], self.device)
        self.ppo.generator.set_state(rng["ppo"])
        position = rng.get("numpy_position", (624, 0, 0.0))  # older checkpoints: not saved
        np.random.set_state(("MT19937", rng["numpy"].numpy(), *position))
        random.setstate((3, tuple(rng["python"]), None))
        self._extend_episodes(own["episodes"])
        self.obs = self.env.set_state(to_numpy(own["env"]))

    def _own_state(self, ckpt: dict[str, Any]) -> dict[str, Any] | None:
        """This rank's generators, envs and episodes in `ckpt`; None where it has none (a
        checkpoint of another number of ranks, or of one rank from before ranks were saved)."""
        world = self.dist.world_size
        ranks = ckpt.get("ranks")
        if world == 1 and not ranks:
            return ckpt
        if ranks and len(ranks) == world:
            return ranks[self.dist.rank]
        if self.dist.is_main:
            print(
                f"note: the checkpoint holds the envs and generators of "
                f"{len(ranks) if ranks else 1} process(es) and this run has {world}: the envs "
                "restart from reset and the random "
                "generators from this run's seeds, so the resumed run is not an exact "
                "continuation (networks, optimiser and schedule are)."
            )
        return None

    # -- training ------------------------------------------------------------------------------
    @torch.no_grad()
    def rollout(self) -> dict[str, float]:
        storage, env, model = self.storage, self.env, self.model
        storage.step = 0
        terms_sum: dict[str, float] = collections.defaultdict(float)
        # The policy's threads; an unfrozen encoder inside the model needs torch's default.
        unfrozen = self.encoder is not None and self.encoder.trainable
        small = self.device.type == "cpu" and not unfrozen
        threads = self.cfg.rollout_threads if small else 0
        start = time.perf_counter()
        for _ in range(storage.num_steps):
            obs = self._model_obs(self.obs)
            with torch_threads(threads):
                actions, log_probs, values = model.act(obs)
            if not torch.isfinite(actions).all():
                raise NonFiniteLossError(
                    "the policy produced non-finite actions (its parameters hold NaN or inf); "
                    "stopping. The last checkpoint is intact; lower the learning rate."
                )
            next_obs, reward, terminated, truncated, info = env.step(actions)
            if not torch.isfinite(reward).all():
                raise NonFiniteLossError("the env returned a non-finite reward; stopping")
            final_values = torch.zeros_like(values)
            if truncated.any():
                final = {k: v[truncated] for k, v in info["final_obs"].items()}
                final_obs = self._model_obs(final)
                with torch_threads(threads):
                    final_values[truncated] = model.value(final_obs)
            storage.add(
                obs, actions, log_probs, values, reward, terminated, truncated, final_values
            )
            for k, v in info["reward_terms"].items():
                terms_sum[k] += float(v.mean())
            done = info["done"]
            if done.any():
                self.episodes["success"].extend(info["success"][done].tolist())
                self.episodes["return"].extend(info["episode_return"][done].tolist())
                self.episodes["length"].extend(info["episode_length"][done].tolist())
                for k, v in info["criteria"].items():
                    self.episodes[k].extend(v[done].tolist())
            self.obs = next_obs
        rollout_time = time.perf_counter() - start
        last_obs = self._model_obs(self.obs)
        with torch_threads(threads):
            last_values = model.value(last_obs)
        storage.advantages, storage.returns = compute_gae(
            storage.rewards,
            storage.values,
            storage.terminated,
            storage.truncated,
            storage.final_values,
            last_values,
            self.cfg.ppo.gamma,
            self.cfg.ppo.gae_lambda,
        )
        stats = {f"reward/{k}": v / storage.num_steps for k, v in terms_sum.items()}
        stats["rollout_time"] = rollout_time
        return stats

    def train_iteration(self) -> dict[str, float]:
        start = time.perf_counter()
        stats = self.rollout()
        t_update = time.perf_counter()
        losses = self.ppo.update(self.storage)
        # After the update: the rollout and its epochs saw one normalisation (see RunningNorm).
        self.model.input.update_normalizer(self.storage.obs)
        update_time = time.perf_counter() - t_update
        self.iteration += 1
        steps = self.storage.num_steps * self.cfg.num_envs * self.dist.world_size
        self.env_steps += steps
        elapsed = time.perf_counter() - start
        ep = self.episodes
        episodes = {
            "success_rate": _mean(ep["success"]),
            "episode_return": _mean(ep["return"]),
            "episode_length": _mean(ep["length"]),
            **{f"criterion/{k}": _mean(ep[k]) for k in self.env.criteria_names},
        }
        # Under torchrun: means over the ranks of what each measured on its own envs and
        # minibatches (reward terms included), in one all-reduce; the timings are rank 0's.
        rollout_time = stats.pop("rollout_time")
        row = {
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            **all_mean_dict({**episodes, **losses, **stats}, self.device),
            "rollout_time": rollout_time,
            "update_time": update_time,
            "iteration_time": elapsed,
            "env_steps_per_s": steps / elapsed,
        }
        return row

    def train(self) -> dict[str, Any]:
        cfg = self.cfg
        resume_from = (self.iteration, self.env_steps) if cfg.resume else None
        logger = Logger(cfg.run_dir, cfg.tensorboard, resume_from) if self.dist.is_main else None
        bar = None
        if cfg.progress and self.dist.is_main:
            from tqdm import tqdm

            bar = tqdm(
                total=cfg.total_iterations,
                initial=self.iteration,
                unit="it",
                desc=f"{cfg.task} ({cfg.obs})",
            )
        start, before = time.perf_counter(), self.train_time_s
        row: dict[str, float] = {}
        try:
            while self.iteration < cfg.total_iterations:
                row = self.train_iteration()
                self.train_time_s = before + time.perf_counter() - start
                if logger:
                    logger.log(row)
                if bar:
                    bar.update(1)
                    bar.set_postfix(
                        success=f"{row['success_rate']:.2f}", ret=f"{row['episode_return']:.1f}"
                    )
                if (
                    self.iteration % cfg.checkpoint_every == 0
                    or self.iteration == cfg.total_iterations
                ):
                    self.save()
        finally:
            if bar:
                bar.close()
            if logger:
                logger.close()
        summary = {
            "task": cfg.task,
            "task_version": cfg.task_version,
            "obs": cfg.obs,
            "iterations": self.iteration,
            "env_steps": self.env_steps,
            "final_success_rate": row.get("success_rate"),
            "final_episode_return": row.get("episode_return"),
            **{f"final_criterion/{k}": row.get(f"criterion/{k}") for k in self.env.criteria_names},
            "wall_clock_s": self.train_time_s,
            "world_size": self.dist.world_size,
            # The process's OpenGL renderer, which drew this run's frames; state runs draw none.
            "gl_renderer": self.env.gl_renderer if cfg.obs == "pixels" else None,
            "init_from": self.init_source,
        }
        if self.dist.is_main:
            with open(os.path.join(cfg.run_dir, "summary.json"), "w") as f:
                json.dump(summary, f, indent=2)
        return summary

    def close(self) -> None:
        self.env.close()


def train(cfg: TrainConfig) -> dict[str, Any]:
    runner = Runner(cfg)
    try:
        return runner.train()
    finally:
        runner.close()


# -- evaluation ----------------------------------------------------------------------------------
def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


class Policy(NamedTuple):
    """A trained run's policy, ready to act: its checkpoint, config, a fresh env and the model."""

    checkpoint: dict[str, Any]
    cfg: TrainConfig
    env: PixMCEnv
    model: ActorCritic
    encoder: Any


def load_policy(run_dir: str, num_envs: int, seed: int) -> Policy:
    """The run's checkpointed policy (in eval mode) on a new env of `num_envs`; the caller closes
    `env`. A frozen encoder whose weights changed, or a checkpoint that does not fit, is refused."""
    ckpt = load_checkpoint(os.path.join(run_dir, CHECKPOINT), "ppo")
    cfg = _config_from_dict(ckpt["config"])
    env = make_run_env(cfg, num_envs, seed)
    try:
        model, encoder = build_model(cfg, env)
        check_encoder(ckpt.get("encoder"), encoder_identity(encoder), cfg)
        try:
            model.load_state_dict(ckpt["model"])
        except RuntimeError as err:
            raise CheckpointError(f"checkpoint does not fit the {cfg.task} model: {err}") from err
    except BaseException:
        env.close()
        raise
    model.eval()
    return Policy(ckpt, cfg, env, model, encoder)


@torch.no_grad()
def evaluate(
    run_dir: str,
    episodes: int = 200,
    num_envs: int = 50,
    seed: int = 12345,
    video_episodes: int = 3,
    video_size: int = 256,
    sample: bool = False,
) -> dict[str, Any]:
    """Deterministic (mean) actions over at least `episodes` episodes; writes eval.json, eval.mp4.

    Every env counts its first ceil(episodes / num_envs) episodes (num_envs is cut to `episodes`
    if larger), so that long and short episodes count alike: the first `episodes` episodes to end
    would over-represent the short ones, which end early by a termination and are mostly failures.

    `sample=True` draws the actions from the policy's Gaussian instead, as in training (torch's
    generator seeded with `seed`), and writes eval-sampled.json / .mp4: a diagnostic beside the
    benchmark's deterministic result, which it leaves in place. The caller's torch generator is
    left as it was."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return _evaluate(run_dir, episodes, num_envs, seed, video_episodes, video_size, sample)


def _evaluate(
    run_dir: str,
    episodes: int,
    num_envs: int,
    seed: int,
    video_episodes: int,
    video_size: int,
    sample: bool,
) -> dict[str, Any]:
    quota = EpisodeQuota(num_envs, episodes)
    ckpt, cfg, env, model, encoder = load_policy(run_dir, quota.num_envs, seed)
    try:
        obs = env.reset(seed=seed)
        successes: list[float] = []
        criteria: dict[str, list[float]] = {k: [] for k in env.criteria_names}
        returns: list[float] = []
        frames: list[np.ndarray] = []
        video_done = 0
        while not quota.complete:
            if video_done < video_episodes:
                third_w = (video_size * 4 // 3) // 16 * 16
                frames.append(
                    np.concatenate(
                        [
                            env.render_camera(0, "wrist", (video_size, video_size)),
                            env.render_camera(0, "third", (video_size, third_w)),
                        ],
                        1,
                    )
                )
            actions, _, _ = model.act(model_obs(obs, encoder), deterministic=not sample)
            obs, _, _, _, info = env.step(actions)
            done = info["done"].cpu()
            if bool(done[0]):
                video_done += 1
            counted = quota.count(done)
            successes.extend(info["success"].cpu()[counted].tolist())
            for k, v in info["criteria"].items():
                criteria[k].extend(v.cpu()[counted].tolist())
            returns.extend(info["episode_return"].cpu()[counted].tolist())
    finally:
        env.close()
    n, k = len(successes), int(sum(successes))
    lo, hi = wilson_interval(k, n)
    result = {
        "task": cfg.task,
        "task_version": cfg.task_version,
        "task_options": list(cfg.task_options),
        "actions": "sampled" if sample else "mean",
        "episodes": n,
        "episodes_per_env": quota.per_env,
        "success_rate": k / n,
        "success_ci95": [lo, hi],
        "mean_return": float(np.mean(returns)),
        "criteria": {
            k: {"rate": sum(v) / n, "ci95": list(wilson_interval(int(sum(v)), n))}
            for k, v in criteria.items()
        },
        "iteration": ckpt["iteration"],
        "env_steps": ckpt["env_steps"],
    }
    stem = os.path.join(run_dir, "eval-sampled" if sample else "eval")
    write_text_atomic(stem + ".json", json.dumps(result, indent=2) + "\n")
    if frames:
        import imageio.v3 as iio

        iio.imwrite(stem + ".mp4", np.stack(frames), fps=30, codec="libx264")
    return result
