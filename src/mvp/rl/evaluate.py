"""Evaluation of a trained run: its policy loaded on a fresh env, deterministic (or sampled)
episodes counted per env, success with a Wilson interval and the task's criteria, a video.

One code path for every kind of run: a PPO run (`mvp train`) and a behaviour-cloning run
(`mvp bc train`) are each loaded as an `Actor` (the env, an act function, the task it trained
on), and `evaluate` / `evaluate_variants` run the same episodes and write the same files for
both (`mvp eval` and `mvp bc eval`)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch

from mvp.encoders.identity import restore_and_check_encoder
from mvp.envs import EpisodeQuota, PixMCEnv
from mvp.envs.core import IMAGE_SIZE
from mvp.envs.tasks import Task, make_task, parse_task_options
from mvp.files import write_text_atomic
from mvp.machine import machine_info
from mvp.rl.build import build_model, make_run_env, model_obs
from mvp.rl.config import TrainConfig, config_from_dict
from mvp.rl.networks import ActorCritic
from mvp.runs.checkpoint import CheckpointError
from mvp.runs.folder import check_writable, read_checkpoint
from mvp.runs.lock import FolderLock

EVAL_LOCK = ".mvp-eval-lock"
"""The lock of a run's evaluation files (`mvp.runs.lock`): one evaluation at a time, beside
the run's own writer."""


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True)
class TaskSetup:
    """The env a run trained on: its task under a rule version with options, its image size and
    visuals. What an evaluation rebuilds, under test-time options on top."""

    task: str
    task_version: int
    task_options: tuple[str, ...] = ()
    image_size: int = IMAGE_SIZE
    visual: str = "fast"
    renderer: str = "mujoco"

    @classmethod
    def of_config(cls, cfg: TrainConfig) -> TaskSetup:
        return cls(
            cfg.task,
            cfg.task_version,
            tuple(cfg.task_options),
            cfg.image_size,
            cfg.visual,
            cfg.renderer or "mujoco",
        )

    def make_task(self, extra: Sequence[str] = ()) -> Task:
        """The task with its options, then `extra` (test-time) options."""
        # Test-time options override the run's own (a variant of what it trained on).
        options = parse_task_options(self.task, self.task_options)
        options |= parse_task_options(self.task, extra)
        return make_task(self.task, self.task_version, **options)

    def make_env(
        self, num_envs: int, seed: int, obs: Sequence[str], extra: Sequence[str] = ()
    ) -> PixMCEnv:
        return PixMCEnv(
            self.make_task(extra),
            num_envs,
            obs=obs,
            image_size=self.image_size,
            seed=seed,
            visual=self.visual,
            renderer=self.renderer,
        )


class Actor(NamedTuple):
    """What an evaluation needs of a trained run, whatever kind trained it."""

    setup: TaskSetup
    env: PixMCEnv
    act: Callable[[dict[str, torch.Tensor], bool], torch.Tensor]
    """(observation, deterministic) -> actions."""
    progress: dict[str, int]
    """Where the run was when its checkpoint was written (iteration and env steps for PPO;
    gradient steps and demonstrations for behaviour cloning)."""
    precision: str | None = None
    """What the frozen encoder computes its features in here ("fp32", "bf16"; None: no
    encoder), which `--encoder-dtype auto` resolves per machine."""


class ActorKind(NamedTuple):
    """How an evaluation loads the runs of one checkpoint kind."""

    setup: Callable[[dict[str, Any]], TaskSetup]
    """checkpoint -> the env it trained on."""
    actor: Callable[[dict[str, Any], int, int, Sequence[str], str | None], Actor]
    """(checkpoint, num_envs, seed, test-time options, renderer or None for the run's) -> its
    policy as an Actor."""


ACTOR_KINDS: dict[str, ActorKind] = {}
"""Checkpoint kind -> its loader, registered by the package that owns the kind (`ppo` here,
`bc` by mvp.imitation.bc when it is imported; the command line imports both)."""


def register_actor_kind(kind: str, setup: Callable, actor: Callable) -> None:
    """Let evaluation load checkpoints of `kind` (see ACTOR_KINDS)."""
    ACTOR_KINDS[kind] = ActorKind(setup, actor)


def read_run(run_dir: str) -> dict[str, Any]:
    """A run folder's checkpoint, of any kind an evaluation knows."""
    return read_checkpoint(run_dir, tuple(ACTOR_KINDS))


def run_setup(ckpt: dict[str, Any]) -> TaskSetup:
    """The TaskSetup of a checkpoint of any kind in ACTOR_KINDS."""
    return ACTOR_KINDS[ckpt["kind"]].setup(ckpt)


def load_actor(
    run_dir: str,
    num_envs: int,
    seed: int,
    options: Sequence[str] = (),
    renderer: str | None = None,
) -> Actor:
    """The run's policy as an Actor on a new env of `num_envs` (the caller closes `env`), its
    wrist frames drawn by `renderer` (None: the run's own setting)."""
    ckpt = read_run(run_dir)
    return ACTOR_KINDS[ckpt["kind"]].actor(ckpt, num_envs, seed, options, renderer)


class Policy(NamedTuple):
    """A trained run's policy, ready to act: its checkpoint, config, a fresh env and the model."""

    checkpoint: dict[str, Any]
    cfg: TrainConfig
    env: PixMCEnv
    model: ActorCritic
    encoder: Any


def with_options(own: Sequence[str], extra: Sequence[str]) -> tuple[str, ...]:
    """A run's task options (KEY=VALUE) with the test-time `extra` ones in place of its own of
    the same keys."""
    keys = {item.partition("=")[0] for item in extra}
    return (*(item for item in own if item.partition("=")[0] not in keys), *extra)


def test_options(setup: TaskSetup, items: Sequence[str]) -> tuple[str, ...]:
    """`items` (KEY=VALUE) checked as test-time options of the run's task: each must be one the
    task lets change at evaluation (Task.test_time_options); one that would change its rules,
    spaces or robot is refused by name."""
    task = setup.make_task()
    parsed = parse_task_options(setup.task, items)
    refused = [k for k in parsed if k not in task.test_time_options]
    if refused:
        allowed = ", ".join(task.test_time_options) or "none"
        name = setup.task
        raise ValueError(
            f"{', '.join(refused)} cannot change at evaluation: it changes {name}'s rules, "
            f"spaces or robot (train a run with it instead); test-time options of {name}: "
            f"{allowed}"
        )
    return tuple(items)


def load_policy(run_dir: str, num_envs: int, seed: int, options: Sequence[str] = ()) -> Policy:
    """The run's checkpointed policy (in eval mode) on a new env of `num_envs`, its task under
    the run's options and then the test-time `options`; the caller closes `env`. A frozen
    encoder whose weights changed, or a checkpoint that does not fit, is refused."""
    return _ppo_policy(read_checkpoint(run_dir, "ppo"), num_envs, seed, options)


def _ppo_policy(
    ckpt: dict[str, Any],
    num_envs: int,
    seed: int,
    options: Sequence[str],
    renderer: str | None = None,
) -> Policy:
    cfg = config_from_dict(ckpt["config"])
    extra = test_options(TaskSetup.of_config(cfg), options)
    env_cfg = dataclasses.replace(
        cfg,
        task_options=with_options(cfg.task_options, extra),
        renderer=renderer or cfg.renderer,  # how frames are drawn, not what the run learned
    )
    env = make_run_env(env_cfg, num_envs, seed)
    try:
        model, encoder = build_model(cfg, env)
        restore_and_check_encoder(ckpt, encoder, cfg)
        try:
            model.load_state_dict(ckpt["model"])
        except RuntimeError as err:
            raise CheckpointError(f"checkpoint does not fit the {cfg.task} model: {err}") from err
    except BaseException:
        env.close()
        raise
    model.eval()
    return Policy(ckpt, cfg, env, model, encoder)


def ppo_actor(
    ckpt: dict[str, Any],
    num_envs: int,
    seed: int,
    options: Sequence[str],
    renderer: str | None = None,
) -> Actor:
    """A PPO run's policy as an Actor: its Gaussian's mean (deterministic) or a sample."""
    _, cfg, env, model, encoder = _ppo_policy(ckpt, num_envs, seed, options, renderer)

    def act(obs: dict[str, torch.Tensor], deterministic: bool) -> torch.Tensor:
        return model.act(model_obs(obs, encoder), deterministic=deterministic)[0]

    progress = {"iteration": ckpt["iteration"], "env_steps": ckpt["env_steps"]}
    precision = None if encoder is None else encoder.precision
    return Actor(TaskSetup.of_config(cfg), env, act, progress, precision)


register_actor_kind(
    "ppo", lambda ckpt: TaskSetup.of_config(config_from_dict(ckpt["config"])), ppo_actor
)


@torch.no_grad()
def evaluate(
    run_dir: str,
    episodes: int = 200,
    num_envs: int = 50,
    seed: int = 12345,
    video_episodes: int = 3,
    video_size: int = 256,
    sample: bool = False,
    options: Sequence[str] = (),
    name: str = "",
    renderer: str | None = None,
) -> dict[str, Any]:
    """Deterministic (mean) actions over at least `episodes` episodes; writes eval.json, eval.mp4.

    `options`: test-time task options (`test_options`), e.g. `distractor=colour`; the result is
    then written as eval-<name>.json (`name`: the variant's, else made from the options) beside
    the benchmark's eval.json, and records them apart from the run's training options.

    Every env counts its first ceil(episodes / num_envs) episodes (num_envs is cut to `episodes`
    if larger), so that long and short episodes count alike: the first `episodes` episodes to end
    would over-represent the short ones, which end early by a termination and are mostly failures.

    `sample=True` draws the actions from the policy's Gaussian instead, as in training (torch's
    generator seeded with `seed`), and writes eval-sampled.json / .mp4: a diagnostic beside the
    benchmark's deterministic result, which it leaves in place. The caller's torch generator is
    left as it was."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return _evaluate(
            run_dir,
            episodes,
            num_envs,
            seed,
            video_episodes,
            video_size,
            sample,
            options,
            name,
            renderer,
        )


def success_by_view(
    successes: Sequence[float], in_view: dict[str, Sequence[bool]]
) -> dict[str, dict[str, Any]]:
    """Per point of interest: the share of episodes that began with it in the wrist image, and
    the success rate (Wilson interval) of those episodes and of the others. A policy that fails
    where the goal starts out of view fails at finding it, not at reading it."""
    out: dict[str, dict[str, Any]] = {}
    ok = np.asarray(successes, dtype=bool)
    for name, seen in in_view.items():
        seen_arr = np.asarray(seen, dtype=bool)
        entry: dict[str, Any] = {"share": float(seen_arr.mean()) if len(seen_arr) else 0.0}
        for key, part in (("in_view", seen_arr), ("out_of_view", ~seen_arr)):
            n, k = int(part.sum()), int(ok[part].sum())
            rate = k / n if n else None
            entry[key] = {"episodes": n, "success_rate": rate, "ci95": list(wilson_interval(k, n))}
        out[name] = entry
    return out


def _stem(sample: bool, options: Sequence[str], name: str) -> str:
    """eval, eval-sampled, eval-<variant>[-sampled]: one file per kind of evaluation."""
    if options and not name:
        name = "_".join(re.sub(r"[^A-Za-z0-9.]+", "-", o) for o in options)
    return "eval" + (f"-{name}" if name else "") + ("-sampled" if sample else "")


def _evaluate(
    run_dir: str,
    episodes: int,
    num_envs: int,
    seed: int,
    video_episodes: int,
    video_size: int,
    sample: bool,
    options: Sequence[str],
    name: str,
    renderer: str | None = None,
) -> dict[str, Any]:
    start = time.perf_counter()
    quota = EpisodeQuota(num_envs, episodes)
    stem = os.path.join(run_dir, _stem(sample, options, name))
    lock = None
    if os.path.isdir(run_dir):  # (a missing folder: load_policy says there is no checkpoint)
        # One evaluation writes a run's evaluation files at a time (training may go on).
        lock = FolderLock(run_dir, "mvp eval", name=EVAL_LOCK)
        check_writable(run_dir, os.path.basename(stem) + ".json")
    setup, env, act, progress, precision = load_actor(
        run_dir, quota.num_envs, seed, options, renderer
    )
    drew = None
    try:
        obs = env.reset(seed=seed)
        at_reset = env.points_in_view()  # each env's current episode's, from its reset
        in_view: dict[str, list[bool]] = {k: [] for k in at_reset}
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
            obs, _, _, _, info = env.step(act(obs, not sample))
            done = info["done"].cpu()
            if bool(done[0]):
                video_done += 1
            counted = quota.count(done)
            successes.extend(info["success"].cpu()[counted].tolist())
            for k, v in info["criteria"].items():
                criteria[k].extend(v.cpu()[counted].tolist())
            returns.extend(info["episode_return"].cpu()[counted].tolist())
            mask = counted.numpy()
            for k, v in at_reset.items():
                in_view[k].extend(v[mask].tolist())
            if done.any():  # the envs that ended are at their next episode's reset
                now, ended = env.points_in_view(), done.numpy()
                for k, v in at_reset.items():
                    v[ended] = now[k][ended]
    finally:
        drew = env.renderer_used  # what drew the wrist frames (None: a state policy's)
        env.close()
    n, k = len(successes), int(sum(successes))
    lo, hi = wilson_interval(k, n)
    result = {
        "task": setup.task,
        "task_version": setup.task_version,
        "task_options": list(setup.task_options),
        "test_options": list(options),
        "variant": name or None,
        "actions": "sampled" if sample else "mean",
        "renderer": drew,
        "episodes": n,
        "episodes_per_env": quota.per_env,
        "success_rate": k / n,
        "success_ci95": [lo, hi],
        "mean_return": float(np.mean(returns)),
        "criteria": {
            k: {"rate": sum(v) / n, "ci95": list(wilson_interval(int(sum(v)), n))}
            for k, v in criteria.items()
        },
        "in_view_at_reset": success_by_view(successes, in_view),
        **progress,
        "seconds": round(time.perf_counter() - start, 2),
        "machine": machine_info(env.device, encoder_precision=precision),
    }
    write_text_atomic(stem + ".json", json.dumps(result, indent=2) + "\n")
    if frames:
        import imageio.v3 as iio  # only when a video is written

        iio.imwrite(stem + ".mp4", np.stack(frames), fps=30, codec="libx264")
    if lock is not None:
        lock.release()
    return result


def evaluate_variants(
    run_dir: str,
    variants: Sequence[str],
    episodes: int = 200,
    num_envs: int = 50,
    seed: int = 12345,
    video_episodes: int = 0,
    frames_out: str | None = None,
    renderer: str | None = None,
) -> list[dict[str, Any]]:
    """One evaluation per named variant of the run's task (`paper`: all of the task's
    `Task.variants`), each written as eval-<variant>.json; the table as variants.json in the run
    folder, and (`frames_out`) a figure of a reset frame of each variant (wrist and third-person
    views) so a reader sees what was tested. Returns the results in order."""
    setup = run_setup(read_run(run_dir))
    known = setup.make_task().variants
    names = list(known) if tuple(variants) == ("paper",) else list(variants)
    unknown = [v for v in names if v not in known]
    if unknown or not names:
        raise ValueError(
            f"{setup.task} has no variant {', '.join(unknown) or '(none given)'}; its variants: "
            f"{', '.join(known) or 'none'} (or `paper` for all)"
        )
    results = [
        evaluate(
            run_dir,
            episodes,
            num_envs,
            seed,
            video_episodes,
            options=known[v],
            name=v,
            renderer=renderer,
        )
        for v in names
    ]
    table = [
        {"variant": v, "options": list(known[v]), **{k: r[k] for k in TABLE_KEYS}}
        for v, r in zip(names, results, strict=True)
    ]
    write_text_atomic(os.path.join(run_dir, "variants.json"), json.dumps(table, indent=2) + "\n")
    if frames_out:
        variant_frames(setup, {v: known[v] for v in names}, frames_out, seed)
    return results


TABLE_KEYS = ("success_rate", "success_ci95", "criteria", "episodes")


def variant_frames(
    setup: TaskSetup, variants: dict[str, tuple[str, ...]], out: str, seed: int = 0
) -> None:
    """A PNG with one row per variant, labelled with its name and test-time options: the wrist
    and third-person views of env 0 at reset."""
    import matplotlib  # only for the figure

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after the backend is chosen

    rows = []
    for options in variants.values():
        env = setup.make_env(1, seed, ("state",), options)
        try:
            env.reset(seed=seed)
            wrist = env.render_camera(0, "wrist", (192, 192))
            rows.append((wrist, env.render_camera(0, "third", (192, 256))))
        finally:
            env.close()
    fig, axes = plt.subplots(
        len(rows), 2, figsize=(4.6, 2.1 * len(rows)), width_ratios=(3, 4), squeeze=False
    )
    for (name, options), (wrist, third), (a, b) in zip(variants.items(), rows, axes, strict=True):
        a.imshow(wrist)
        b.imshow(third)
        for ax in (a, b):
            ax.set_xticks([])
            ax.set_yticks([])
        a.set_ylabel(name + ("\n" + " ".join(options) if options else ""), fontsize=8)
    axes[0, 0].set_title("wrist camera", fontsize=9)
    axes[0, 1].set_title("third person", fontsize=9)
    fig.suptitle(f"{setup.task}-v{setup.task_version}: test-time variants at reset", fontsize=9)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
