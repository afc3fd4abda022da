"""Evaluation of a trained PPO run: its policy loaded on a fresh env, deterministic (or sampled)
episodes counted per env, success with a Wilson interval and the task's criteria, a video."""

from __future__ import annotations

import json
import math
import os
from typing import Any, NamedTuple

import numpy as np
import torch

from mvp.envs import EpisodeQuota, PixMCEnv
from mvp.files import write_text_atomic
from mvp.rl.build import build_model, check_encoder, encoder_identity, make_run_env, model_obs
from mvp.rl.config import TrainConfig, config_from_dict
from mvp.rl.networks import ActorCritic
from mvp.runs.checkpoint import CheckpointError
from mvp.runs.folder import check_writable, read_checkpoint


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
    ckpt = read_checkpoint(run_dir, "ppo")
    cfg = config_from_dict(ckpt["config"])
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
    stem = os.path.join(run_dir, "eval-sampled" if sample else "eval")
    if os.path.isdir(run_dir):  # (a missing folder: load_policy says there is no checkpoint)
        check_writable(run_dir, os.path.basename(stem) + ".json")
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
    write_text_atomic(stem + ".json", json.dumps(result, indent=2) + "\n")
    if frames:
        import imageio.v3 as iio

        iio.imwrite(stem + ".mp4", np.stack(frames), fps=30, codec="libx264")
    return result
