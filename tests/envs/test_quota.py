from __future__ import annotations

import pytest
import torch

from mvp.envs import EpisodeQuota


def test_each_env_counts_its_first_episodes_however_short() -> None:
    quota = EpisodeQuota(num_envs=2, episodes=4)
    assert quota.per_env == 2
    counted = torch.zeros(2, dtype=torch.long)
    steps = 0
    while not quota.complete:
        steps += 1
        # Env 0's episodes end every step (short, like terminated failures), env 1's every 3rd.
        counted += quota.count(torch.tensor([True, steps % 3 == 0]))
    assert steps == 6 and counted.tolist() == [2, 2]  # not env 0's first 4 alone
    assert quota.ended.tolist() == [6, 2]


def test_the_quota_rounds_up_and_refuses_nothing_to_count() -> None:
    assert EpisodeQuota(num_envs=50, episodes=201).per_env == 5
    few = EpisodeQuota(num_envs=8, episodes=5)  # more envs than episodes: 5 envs, one each
    assert few.num_envs == 5 and few.per_env == 1 and few.ended.shape == (5,)
    with pytest.raises(ValueError, match="at least one env and one episode"):
        EpisodeQuota(num_envs=4, episodes=0)
    with pytest.raises(ValueError, match="--num-envs"):
        EpisodeQuota(num_envs=0, episodes=4)


def test_evaluations_refuse_zero_envs_instead_of_running_one(tmp_path) -> None:
    from mvp.cli.solve import SolveConfig
    from mvp.cli.solve import main as solve
    from mvp.rl.evaluate import evaluate

    with pytest.raises(ValueError, match="--num-envs must be positive, got 0"):
        solve(SolveConfig(task="FrankaReach", episodes=2, num_envs=0))
    with pytest.raises(ValueError, match="num_envs=0"):
        evaluate(str(tmp_path), episodes=2, num_envs=0, video_episodes=0)
