"""Which finished episodes an evaluation counts.

Counting the first N episodes to end, over envs stepped together, over-represents short
episodes: those cut short by a termination (an arm contact, a dropped object), mostly failures,
end first. Counting each env's first k episodes counts long and short ones alike."""

from __future__ import annotations

import math

import torch


class EpisodeQuota:
    """Each env counts its first ceil(episodes / num_envs) finished episodes. `num_envs` is cut
    to `episodes` (an env more would only add episodes); step `self.num_envs` envs."""

    def __init__(self, num_envs: int, episodes: int):
        if num_envs < 1 or episodes < 1:
            raise ValueError(
                f"an evaluation needs at least one env and one episode, got num_envs={num_envs}, "
                f"episodes={episodes}; pass --num-envs and --episodes of 1 or more"
            )
        self.num_envs = min(num_envs, episodes)
        self.per_env = math.ceil(episodes / self.num_envs)
        self.ended = torch.zeros(self.num_envs, dtype=torch.long)

    def count(self, done: torch.Tensor) -> torch.Tensor:
        """The envs whose episode, ended this step (`done`, bool per env), is counted."""
        done = done.cpu()
        counted = done & (self.ended < self.per_env)
        self.ended += done
        return counted

    @property
    def complete(self) -> bool:
        """Every env has finished its quota."""
        return bool((self.ended >= self.per_env).all())
