"""What a PPO run builds from its config: the env, the actor-critic (with the frozen encoder for
pixels) and the model's input from an observation. The checks that a frozen encoder still loads
the weights a policy was trained on are the encoders' own (mvp.encoders.identity)."""

from __future__ import annotations

from typing import Any

import torch

from mvp.envs import PixMCEnv
from mvp.rl.config import TrainConfig, obs_keys, run_task
from mvp.rl.networks import ActorCritic, StateInput
from mvp.rl.pixel_input import EncoderPixelInput, PixelInput
from mvp.runs.folder import torch_threads


def build_model(
    cfg: TrainConfig, env: PixMCEnv, device: torch.device | str = "cpu"
) -> tuple[ActorCritic, torch.nn.Module | None]:
    """The actor-critic for `cfg.obs`, and the encoder for pixels (None for state).

    With pixels the frozen encoder is not part of the model: it runs once per env step and the
    rollout stores its features (docs/encoders.md); the model starts at the trainable LayerNorm.
    With `unfreeze` the encoder is the model's first layer, trained with it, and the rollout
    stores images.
    """
    hidden, std, norm_value = cfg.ppo.hidden, cfg.ppo.init_std, cfg.ppo.normalize_value
    if cfg.obs == "state":
        for flag, on in (
            ("--unfreeze", cfg.unfreeze),
            ("--encoder-random", cfg.encoder_random),
            ("--encoder-readout", cfg.encoder_readout != "auto"),
            ("--ppo.critic-obs state", cfg.ppo.critic_obs == "state"),
            ("--encoder-compile", cfg.encoder_compile),
        ):
            if on:
                raise ValueError(f"{flag} is for pixel runs: it needs --obs pixels")
        with torch_threads(1):  # orthogonal init is a QR: its result depends on the thread count
            state_input = StateInput(env.state_dim, normalize=cfg.ppo.normalize_obs)
            model = ActorCritic(state_input, env.action_dim, hidden, std, norm_value)
        return model.to(device), None
    if cfg.ppo.normalize_obs:
        raise ValueError(
            "--ppo.normalize-obs standardises the oracle state: it needs --obs state (the pixel "
            "features go through their own trainable LayerNorm)"
        )

    cfg.check_encoder_obs(cfg.obs)  # (not at config time: a --resume starts from a bare one)
    encoder = cfg.load_encoder(cfg.image_size, cfg.seed, device)
    with torch_threads(1):  # as above: the same networks whatever the thread count
        if cfg.unfreeze:
            pixel_input = EncoderPixelInput(encoder, env.proprio_dim)
        else:
            pixel_input = PixelInput.from_encoder(encoder, env.proprio_dim)
        # An asymmetric critic reads the raw oracle state, as the oracle runs' critic does.
        critic_input = StateInput(env.state_dim) if cfg.ppo.critic_obs == "state" else None
        model = ActorCritic(
            pixel_input, env.action_dim, hidden, std, norm_value, critic_input=critic_input
        )
    return model.to(device), encoder


def make_run_env(cfg: TrainConfig, num_envs: int, seed: int, device: Any = "cpu") -> PixMCEnv:
    """The env of a run: its task with its options, its observations, image size and visuals."""
    return PixMCEnv(
        run_task(cfg),
        num_envs,
        obs=obs_keys(cfg),
        image_size=cfg.image_size,
        device=device,
        seed=seed,
        visual=cfg.visual,
        renderer=cfg.renderer or "mujoco",
    )


def model_obs(
    obs: dict[str, torch.Tensor], encoder: torch.nn.Module | None
) -> dict[str, torch.Tensor]:
    """The env's observation as the model's input: frozen features replace the pixels."""
    if encoder is None:
        return {"state": obs["state"].float()}
    if encoder.trainable:  # --unfreeze: the model runs the encoder itself
        out = {"pixels": obs["pixels"], "proprio": obs["proprio"].float()}
    else:
        out = {"features": encoder(obs["pixels"]), "proprio": obs["proprio"].float()}
    if "state" in obs:  # an asymmetric critic's input (--ppo.critic-obs state)
        out["state"] = obs["state"].float()
    return out
