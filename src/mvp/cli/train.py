"""`mvp train`: PPO on a PixMC task; `mvp eval`: evaluate a run's last checkpoint."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Literal

import mvp.imitation.bc  # noqa: F401  (registers the `bc` checkpoint kind: `mvp eval` of BC runs)
from mvp.rl.config import TrainConfig
from mvp.rl.evaluate import evaluate
from mvp.rl.runner import train
from mvp.runs.checks import check_numbers


def main_train(cfg: TrainConfig) -> None:
    summary = train(cfg)
    if os.environ.get("RANK", "0") == "0":
        print(json.dumps(summary, indent=2))


@dataclass
class EvalConfig:
    """Evaluate a training run with deterministic (mean) actions (`--sample`: sampled ones)."""

    run: str
    """Run folder (holds checkpoint.pt and config.json)."""
    episodes: int = 200
    """Finished episodes to average over."""
    num_envs: int = 50
    """Envs stepped together."""
    seed: int = 12345
    """Seed of the evaluation episodes (different from training by default)."""
    video_episodes: int = 3
    """Episodes of env 0 recorded into eval.mp4 (wrist and third-person views)."""
    sample: bool = False
    """Draw actions from the policy's Gaussian as in training, not its mean; writes
    eval-sampled.json/.mp4 and leaves the benchmark's deterministic eval.json alone."""

    task_options: tuple[str, ...] = ()
    """Test-time task options as KEY=VALUE, e.g. `distractor=colour` (the paper's
    generalisation test): the run's task with these on top of its training options; options
    that change the rules, spaces or robot are refused. Written as eval-<options>.json."""
    variants: tuple[str, ...] = ()
    """Named variants to evaluate one after the other (`paper`: all of the task's, e.g. Pick's
    none, colour, shape, size, sphere, cylinder): eval-<variant>.json each, variants.json for
    the table and variants.png with a reset frame of each."""
    renderer: Literal["mujoco", "batch", "auto"] | None = None
    """How the wrist frames are drawn (as `mvp train --renderer`; the same frames); unset: the
    run's own setting. The evaluation file says which drew them (`renderer`)."""

    def __post_init__(self) -> None:
        check_numbers(self, positive=("episodes", "num_envs"), non_negative=("video_episodes",))
        if self.task_options and self.variants:
            raise ValueError("--task-options and --variants: give one (a variant names options)")


def main_eval(cfg: EvalConfig) -> None:
    if cfg.variants:
        _main_variants(cfg)
        return
    result = evaluate(
        cfg.run,
        cfg.episodes,
        cfg.num_envs,
        cfg.seed,
        cfg.video_episodes,
        sample=cfg.sample,
        options=cfg.task_options,
        renderer=cfg.renderer,
    )
    print_eval(result)


def print_eval(result: dict) -> None:
    """The task's criteria, then (the last line) the success rate with its interval."""
    for name, c in result["criteria"].items():
        lo, hi = c["ci95"]
        print(f"  criterion {name}: {c['rate']:.3f} (95% CI {lo:.3f}-{hi:.3f})")
    for name, v in result.get("in_view_at_reset", {}).items():
        rates = ", ".join(
            f"{'-' if v[k]['success_rate'] is None else format(v[k]['success_rate'], '.3f')} "
            f"over the {v[k]['episodes']} {label}"
            for k, label in (("in_view", "in view"), ("out_of_view", "out of view"))
        )
        print(f"  {name} in view at reset: {v['share']:.3f} of episodes; success {rates}")
    lo, hi = result["success_ci95"]
    options = "".join(f" {o}" for o in result["task_options"])
    if result["test_options"]:
        options += " | at test time:" + "".join(f" {o}" for o in result["test_options"])
    task = f"{result['task']}-v{result['task_version']}"
    print(
        f"{task}{options} ({result['actions']} actions): "
        f"success {result['success_rate']:.3f} "
        f"(95% CI {lo:.3f}-{hi:.3f}) over {result['episodes']} episodes, "
        f"mean return {result['mean_return']:.2f}"
    )


def _main_variants(cfg: EvalConfig) -> None:
    from mvp.rl.evaluate import evaluate_variants

    frames = os.path.join(cfg.run, "variants.png")
    results = evaluate_variants(
        cfg.run,
        cfg.variants,
        cfg.episodes,
        cfg.num_envs,
        cfg.seed,
        cfg.video_episodes,
        frames,
        renderer=cfg.renderer,
    )
    first = results[0]
    print(f"{first['task']}-v{first['task_version']}, {cfg.run} (mean actions)")
    print("| variant | test-time options | success (95 % CI) | criteria |")
    print("|---|---|---|---|")
    for r in results:
        lo, hi = r["success_ci95"]
        crit = "; ".join(f"{k} {c['rate']:.3f}" for k, c in r["criteria"].items())
        opts = " ".join(r["test_options"]) or "none"
        print(f"| {r['variant']} | {opts} | {r['success_rate']:.3f} ({lo:.2f}–{hi:.2f}) | {crit} |")
    print(f"wrote {os.path.join(cfg.run, 'variants.json')} and {frames}")
