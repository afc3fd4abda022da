"""The PPO training loop: rollouts, updates, logging, checkpoints, resume (one rank of it under
torchrun). Its config is `mvp.rl.config.TrainConfig`; evaluation is `mvp.rl.evaluate`."""

from __future__ import annotations

import collections
import dataclasses
import os
import random
import time
from typing import Any

import numpy as np
import torch

from mvp.encoders.identity import (
    check_encoder,
    encoder_identity,
    random_encoder_weights,
    restore_random_encoder,
)
from mvp.machine import machine_info
from mvp.rl.build import build_model, make_run_env, model_obs
from mvp.rl.config import TrainConfig, config_from_dict
from mvp.rl.gae import compute_gae
from mvp.rl.ppo import PPO
from mvp.rl.storage import RolloutStorage
from mvp.runs import (
    CHECKPOINT,
    CONFIG,
    SUMMARY,
    CheckpointError,
    MetricsLog,
    NonFiniteLossError,
    RunFolderError,
    all_mean_dict,
    broadcast_parameters,
    check_new_run_dir,
    choose_device,
    default_run_dir,
    progress_bar,
    read_checkpoint,
    resume_config,
    save_checkpoint,
    to_numpy,
    torch_threads,
    write_json,
)
from mvp.runs.lock import rank0_lock
from mvp.runs.metrics import last_row


def _mean(values: collections.deque) -> float:
    """Mean of the window's episodes; 0 before any episode ended."""
    return float(np.mean(values)) if values else 0.0


RESUME_MAY_CHANGE = (
    "iterations",
    "progress",
    "checkpoint_every",
    "tensorboard",
    "device",
    "renderer",
)
"""What `--resume` may change: the budget (the cosine schedule then spans the new one, from
where the run is), the progress bar, the checkpoint interval, TensorBoard logging, the device
(on another device the continuation is not bit-exact: its random generators differ) and the
renderer (the same frames but for rare edge pixels: not bit-exact either)."""


class Runner:
    """One rank of PPO training; rank 0 writes logs and checkpoints."""

    def __init__(self, cfg: TrainConfig):
        # One writer per run folder (rank 0 writes it): taken before the folder is read.
        self._lock = rank0_lock(cfg.resume or cfg.run_dir, "mvp train")
        try:
            self._init(cfg)
        except BaseException:
            if self._lock is not None:
                self._lock.release()
            raise

    def _init(self, cfg: TrainConfig) -> None:
        checkpoint = None
        if cfg.resume:
            checkpoint = read_checkpoint(cfg.resume, "ppo")
            resumed = config_from_dict(checkpoint["config"])
            cfg = dataclasses.replace(
                resume_config(resumed, cfg, RESUME_MAY_CHANGE),
                resume=cfg.resume,
                run_dir=cfg.resume,
            )
            done = checkpoint["iteration"]
            finished = os.path.exists(os.path.join(cfg.resume, SUMMARY))
            # (at its budget without summary.json: killed after its last checkpoint, before the
            # summary; the resume then writes the summary and trains no further)
            if done > cfg.total_iterations or (done == cfg.total_iterations and finished):
                more = "pass --iterations M" if cfg.iterations == resumed.iterations else "raise it"
                raise RunFolderError(
                    f"{cfg.resume} is at iteration {done} of {cfg.total_iterations}: "
                    f"{'finished already' if done == resumed.total_iterations else 'past that'}; "
                    f"to train on, {more} (more than {done}) with --resume"
                )
        self.dist, self.device = choose_device(cfg.device)
        if not cfg.run_dir:
            name = f"{cfg.task}-v{cfg.task_version}-{cfg.obs}-s{cfg.seed}"
            cfg = dataclasses.replace(cfg, run_dir=default_run_dir(name))
            self._lock = rank0_lock(cfg.run_dir, "mvp train")
        if cfg.ppo.normalize_value is None:  # PPO settings set after the config was made: the
            cfg = dataclasses.replace(cfg)  # preset resolved now, so the run stores what it used
        self.cfg = cfg
        # --init-from's checkpoint, read before any env is built (as --resume's is): a missing or
        # unreadable file, or the run's own folder, fails at once.
        source = self._read_init_source(cfg) if checkpoint is None and cfg.init_from else None
        if checkpoint is None:
            check_new_run_dir(cfg.run_dir)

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
        self.ppo = PPO(
            self.model, cfg.ppo, cfg.total_iterations, cfg.lr, seed=cfg.seed + self.dist.rank
        )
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
        self.machine = machine_info(self.device)
        self._log_time = 0.0  # the last iteration's logging and checkpoint, in seconds
        self.machines_before: list[dict[str, Any]] = []  # earlier sessions' (a resumed run)
        self.init_source: dict[str, Any] | None = None
        if checkpoint is not None:
            self._restore(checkpoint)
            self.init_source = checkpoint.get("init_from")
        elif source is not None:
            self._init_from(cfg.init_from, source)
        if self.dist.is_main:
            write_json(cfg.run_dir, CONFIG, cfg)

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
            "encoder_weights": random_encoder_weights(self.encoder),
            "optimizer": self.ppo.optimizer.state_dict(),
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "ppo_epoch": self.ppo.epoch,
            **(ranks[0] if ranks else self._rank_state()),
            "train_time_s": self.train_time_s,
            "init_from": self.init_source,
            "machines": [*self.machines_before, self.machine],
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
            path = os.path.join(self.cfg.run_dir, CHECKPOINT)
            save_checkpoint(path, self._payload(ranks), "ppo")
        if ranks is not None:
            torch.distributed.barrier()  # no rank goes on before the file is whole

    def _load_networks(self, ckpt: dict[str, Any]) -> None:
        """The checkpoint's model and Adam state, after checking they belong to this run's setup."""
        if ckpt["task"] != self.cfg.task or ckpt["obs"] != self.cfg.obs:
            raise CheckpointError(
                f"checkpoint is for {ckpt['task']} ({ckpt['obs']}), "
                f"not {self.cfg.task} ({self.cfg.obs})"
            )
        version = ckpt["config"]["task_version"]
        if version != self.cfg.task_version:
            raise CheckpointError(
                f"checkpoint was trained under {ckpt['task']}-v{version}'s rules, and this run is "
                f"{self.cfg.task}-v{self.cfg.task_version}: a policy and its curves stay under one "
                f"version (start afresh, or pass --task-version {version} to train on under the "
                "checkpoint's rules)"
            )
        if ckpt.get("encoder_weights"):  # random weights: the very ones trained on
            restore_random_encoder(self.encoder, ckpt["encoder_weights"])
            self.encoder_identity = encoder_identity(self.encoder)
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
        return read_checkpoint(cfg.init_from, "ppo")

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
        # (a checkpoint from before machines were kept: none known)
        self.machines_before = [m for m in ckpt.get("machines", ()) if m != self.machine]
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
        parts = collections.defaultdict(float)  # seconds by part (`time/...` in the metrics)
        env.time_parts.update(physics=0.0, render=0.0)
        for _ in range(storage.num_steps):
            t0 = time.perf_counter()
            obs = self._model_obs(self.obs)
            t1 = time.perf_counter()
            with torch_threads(threads):
                actions, log_probs, values = model.act(obs)
            t2 = time.perf_counter()
            parts["encode"] += t1 - t0
            parts["policy"] += t2 - t1
            if not torch.isfinite(actions).all():
                raise NonFiniteLossError(
                    "the policy produced non-finite actions (its parameters hold NaN or inf); "
                    "stopping. The last checkpoint is intact; lower the learning rate."
                )
            t0 = time.perf_counter()
            next_obs, reward, terminated, truncated, info = env.step(actions)
            parts["env"] += time.perf_counter() - t0
            if not torch.isfinite(reward).all():
                raise NonFiniteLossError("the env returned a non-finite reward; stopping")
            final_values = torch.zeros_like(values)
            if truncated.any():
                t0 = time.perf_counter()
                final = {k: v[truncated] for k, v in info["final_obs"].items()}
                final_obs = self._model_obs(final)
                with torch_threads(threads):
                    final_values[truncated] = model.value(final_obs)
                parts["encode"] += time.perf_counter() - t0  # (the final frames' features)
            storage.add(
                obs, actions, log_probs, values, reward, terminated, truncated, final_values
            )
            for k, v in info["reward_terms"].items():
                terms_sum[k] += float(v.mean())
            for k, v in info["raw_terms"].items():
                terms_sum[f"raw/{k}"] += float(v.mean())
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
        stats = {  # weighted terms as reward/<term>, the unweighted ones as raw/<term>
            (k if k.startswith("raw/") else f"reward/{k}"): v / storage.num_steps
            for k, v in terms_sum.items()
        }
        stats["rollout_time"] = rollout_time
        # The rollout by part: the frozen encoder, the policy's forward, the env's physics and
        # wrist rendering (its own timers), the rest of env.step (observations, rewards, resets,
        # transfers to and from the render processes), and everything else (storage, logging).
        physics, render = env.time_parts["physics"], env.time_parts["render"]
        stats |= {
            "time/encode": parts["encode"],
            "time/policy": parts["policy"],
            "time/physics": physics,
            "time/render": render,
            "time/env_other": parts["env"] - physics - render,
            "time/rollout_other": rollout_time - parts["encode"] - parts["policy"] - parts["env"],
        }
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
        parts = {k: stats.pop(k) for k in list(stats) if k.startswith("time/")}
        row = {
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            **all_mean_dict({**episodes, **losses, **stats}, self.device),
            "rollout_time": rollout_time,
            "update_time": update_time,
            "iteration_time": elapsed,
            "env_steps_per_s": steps / elapsed,
            **parts,
            # The previous iteration's metrics row and checkpoint (after its own row was made).
            "time/log_and_checkpoint": self._log_time,
        }
        return row

    def train(self) -> dict[str, Any]:
        cfg = self.cfg
        resume_from = (self.iteration, self.env_steps) if cfg.resume else None
        main = self.dist.is_main
        logger = (
            MetricsLog(cfg.run_dir, "iteration", "env_steps", cfg.tensorboard, resume_from)
            if main
            else None
        )
        desc = f"{cfg.task} ({cfg.obs})"
        bar = progress_bar(cfg.progress and main, cfg.total_iterations, self.iteration, "it", desc)
        start, before = time.perf_counter(), self.train_time_s
        row: dict[str, float] = {}
        try:
            while self.iteration < cfg.total_iterations:
                row = self.train_iteration()
                t_log = time.perf_counter()
                self.train_time_s = before + t_log - start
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
                self._log_time = time.perf_counter() - t_log
        finally:
            if bar:
                bar.close()
            if logger:
                logger.close()
        if not row and main:  # nothing left to train (see __init__): the last logged row
            row = last_row(cfg.run_dir, "iteration", self.iteration)
        summary = {
            "task": cfg.task,
            "task_version": cfg.task_version,
            "obs": cfg.obs,
            "iterations": self.iteration,
            "env_steps": self.env_steps,
            "learning_rate": cfg.lr,  # the initial rate: the preset's or --learning-rate
            "final_success_rate": row.get("success_rate"),
            "final_episode_return": row.get("episode_return"),
            **{f"final_criterion/{k}": row.get(f"criterion/{k}") for k in self.env.criteria_names},
            "wall_clock_s": self.train_time_s,
            "world_size": self.dist.world_size,
            # The process's OpenGL renderer, which drew this run's frames; state runs draw none.
            "gl_renderer": self.env.gl_renderer if cfg.obs == "pixels" else None,
            "renderer": self.env.renderer_used if cfg.obs == "pixels" else None,
            "init_from": self.init_source,
            # The weights the features came from (name, source, SHA-256) and the precision they
            # were computed in (`--encoder-dtype auto` is bf16 only where the CPU or GPU has it):
            # runs of one study on other machines can differ here.
            "encoder": self.encoder_identity,
            "encoder_precision": None if self.encoder is None else self.encoder.precision,
            # Where it trained (CPU and its flags, threads, versions, commit): the machine of
            # this session, and of each earlier session of a resumed run that differs from it.
            "machine": self.machine,
            "machines_before": [m for m in self.machines_before if m != self.machine],
        }
        if main:
            write_json(cfg.run_dir, SUMMARY, summary)
        return summary

    def close(self) -> None:
        self.env.close()
        if self._lock is not None:
            self._lock.release()


def train(cfg: TrainConfig) -> dict[str, Any]:
    runner = Runner(cfg)
    try:
        return runner.train()
    finally:
        runner.close()
