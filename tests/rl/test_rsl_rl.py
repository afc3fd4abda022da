"""rsl_rl's on-policy runner trains on a PixMC env through the adapter."""

from __future__ import annotations

import pytest

pytest.importorskip("rsl_rl")

from rsl_rl.runners import OnPolicyRunner  # noqa: E402

from mvp.envs.rsl_rl import RslRlEnv, rsl_rl_config  # noqa: E402
from mvp.rl.ppo import PPOConfig  # noqa: E402


def test_on_policy_runner_two_iterations(tmp_path) -> None:
    env = RslRlEnv("FrankaReach", num_envs=8, seed=0)
    try:
        cfg = rsl_rl_config(PPOConfig(num_steps=16, epochs=2, num_minibatches=2))
        runner = OnPolicyRunner(env, cfg, log_dir=str(tmp_path), device="cpu")
        before = [p.detach().clone() for p in runner.alg.actor.parameters()]
        runner.learn(num_learning_iterations=2)
        assert runner.current_learning_iteration >= 1
        after = list(runner.alg.actor.parameters())
        assert any(not (a == b).all() for a, b in zip(before, after, strict=True))
        assert env.env.episode_step.max() <= env.max_episode_length
    finally:
        env.close()


def test_pixels_rejected() -> None:
    with pytest.raises(ValueError, match="flat vectors"):
        RslRlEnv("FrankaReach", num_envs=1, obs=("pixels",))
