"""rsl_rl's on-policy runner trains on a PixMC env through the adapter."""

from __future__ import annotations

import pytest

pytest.importorskip("rsl_rl")

from rsl_rl.runners import OnPolicyRunner  # noqa: E402

from mvp.rl.ppo import PPOConfig  # noqa: E402
from mvp.rl.rsl_rl import RslRlEnv, rsl_rl_config  # noqa: E402


def test_on_policy_runner_two_iterations(tmp_path) -> None:
    env = RslRlEnv("FrankaReach", num_envs=8, seed=0)
    try:
        ppo = PPOConfig(num_steps=16, epochs=2, num_minibatches=2, normalize_obs=True)
        cfg = rsl_rl_config(ppo)
        runner = OnPolicyRunner(env, cfg, log_dir=str(tmp_path), device="cpu")
        before = [p.detach().clone() for p in runner.alg.actor.parameters()]
        runner.learn(num_learning_iterations=2)
        assert runner.current_learning_iteration >= 1
        after = list(runner.alg.actor.parameters())
        assert any(not (a == b).all() for a, b in zip(before, after, strict=True))
        assert env.env.episode_step.max() <= env.max_episode_length
        assert runner.alg.actor.obs_normalizer.count.item() > 0  # normalize_obs: rsl_rl's own
    finally:
        env.close()


def test_normalize_value_refused() -> None:
    with pytest.raises(ValueError, match="normalize_value"):
        rsl_rl_config(PPOConfig(normalize_value=True))


def test_pixels_rejected() -> None:
    with pytest.raises(ValueError, match="flat vectors"):
        RslRlEnv("FrankaReach", num_envs=1, obs=("pixels",))
