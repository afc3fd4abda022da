"""`mvp solve`: run a task's scripted solver (privileged state, inverse kinematics) and report its
success rate over seeded episodes — a check that the task's physics lets it be solved."""

from __future__ import annotations

import time
from dataclasses import dataclass

from mvp.runs.checks import check_numbers


@dataclass
class SolveConfig:
    """Run the scripted solver of a task and print its success rate."""

    task: str = "FrankaPick"
    """Registered task name (see `mvp tasks`)."""
    task_version: int = -1
    """Rule version of the task (-1: the benchmark's; 0: the first draft's, for comparison)."""
    episodes: int = 16
    """Finished episodes to measure: each env's first ceil(episodes / num_envs)."""
    num_envs: int = 8
    """Envs stepped together (at most `episodes`)."""
    seed: int = 0
    """Reset seed: the same seed gives the same episodes."""
    object: str | None = None
    """Pick / Move only: the pick object ("box", "sphere", "cylinder" or a .obj / .stl file)."""
    distractor: str | None = None
    """Pick / Move only: a distractor ("colour", "shape", "size")."""

    def __post_init__(self) -> None:
        check_numbers(self, positive=("episodes", "num_envs"))


def main(cfg: SolveConfig) -> dict[str, float]:
    import numpy as np

    from mvp.envs import VERSION, EpisodeQuota, PixMCEnv, make_task
    from mvp.envs.scripted import make_solver

    options = {k: v for k, v in (("object", cfg.object), ("distractor", cfg.distractor)) if v}
    start = time.perf_counter()
    quota = EpisodeQuota(cfg.num_envs, cfg.episodes)
    task = make_task(cfg.task, VERSION if cfg.task_version == -1 else cfg.task_version, **options)
    with PixMCEnv(task, quota.num_envs, obs=("state",), seed=cfg.seed) as env:
        solver = make_solver(env)
        env.reset(seed=cfg.seed)
        success, returns, lengths, terminated = [], [], [], 0
        while not quota.complete:
            _, _, term, _, info = env.step(solver.act())
            for i in np.flatnonzero(quota.count(info["done"]).numpy()):
                success.append(float(info["success"][i]))
                returns.append(float(info["episode_return"][i]))
                lengths.append(int(info["episode_length"][i]))
                terminated += bool(term[i])
    result = {
        "task": task.id,
        "success_rate": float(np.mean(success)),
        "episodes": len(success),
        "terminated": terminated,
        "mean_return": float(np.mean(returns)),
        "mean_length": float(np.mean(lengths)),
        "seconds": time.perf_counter() - start,
    }
    print(
        f"{task.id}{' ' + str(options) if options else ''}: success {result['success_rate']:.3f} "
        f"over {len(success)} episodes (seed {cfg.seed}), {terminated} ended early, "
        f"mean return {result['mean_return']:.1f}, mean length {result['mean_length']:.0f}, "
        f"{result['seconds']:.0f} s"
    )
    return result
