"""PPO for PixMC: actor-critic, rollout storage, GAE, the PPO update and the training runner."""
