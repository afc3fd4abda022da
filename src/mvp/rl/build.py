"""What a PPO run builds from its config: the env, the actor-critic (with the frozen encoder for
pixels), the model's input from an observation, and the check that a frozen encoder still loads
the weights a policy was trained on."""

from __future__ import annotations

from typing import Any

import torch

from mvp.envs import PixMCEnv
from mvp.rl.config import TrainConfig, obs_keys, run_task
from mvp.rl.networks import ActorCritic, StateInput
from mvp.runs.checkpoint import CheckpointError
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
    if not cfg.encoder:
        raise ValueError("--obs pixels needs --encoder NAME_OR_PATH (see `mvp encoders list`)")
    from mvp.encoders import load_encoder
    from mvp.rl.pixel_input import EncoderPixelInput, PixelInput

    encoder = load_encoder(
        cfg.encoder,
        image_size=cfg.image_size,
        path=cfg.encoder_path or None,
        dtype=cfg.encoder_dtype,
        device=device,
        compile=cfg.encoder_compile,
        seed=cfg.seed,
        random_weights=cfg.encoder_random,
    )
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
    )


def encoder_identity(encoder: Any) -> dict[str, Any] | None:
    """What a checkpoint records of its encoder: name, source, weights hash, trained or not."""
    if encoder is None:
        return None
    report = encoder.load_report
    return {
        "name": encoder.name,
        "source": report.source if report else "",
        "sha256": encoder.fingerprint(),
        "trained": encoder.trainable,
    }


RANDOM_WEIGHTS_MAX_BYTES = 256 * 2**20
"""Largest random encoder a checkpoint keeps the weights of (ViT-S is 88 MB in fp32, ViT-B 344
MB); a larger one is drawn again from its seed, and `check_encoder` refuses it if the draw
differs."""


def random_encoder_weights(encoder: Any) -> dict[str, torch.Tensor] | None:
    """The weights of a frozen encoder with random weights, for the run's checkpoint: evaluation
    and `--resume` then use the very weights the policy was trained on instead of drawing them
    again from the seed (a training process once drew other weights than every later draw of the
    same seed, docs/notes/bc-ranking.md). None for loaded weights (their file is the record),
    unfrozen encoders (part of the model's state) and encoders over RANDOM_WEIGHTS_MAX_BYTES."""
    report = getattr(encoder, "load_report", None)
    if encoder is None or encoder.trainable or report is None or report.format != "random":
        return None
    state = encoder.state_dict()
    if sum(t.numel() * t.element_size() for t in state.values()) > RANDOM_WEIGHTS_MAX_BYTES:
        return None
    return {k: t.detach().to("cpu") for k, t in state.items()}  # frozen: no copy needed


def restore_random_encoder(encoder: Any, saved: dict[str, torch.Tensor] | None) -> None:
    """Put a checkpoint's random encoder weights (`random_encoder_weights`) into `encoder`."""
    if encoder is None or not saved:
        return
    try:
        encoder.load_state_dict(saved)
    except RuntimeError as err:
        raise CheckpointError(
            f"the checkpoint's random encoder weights do not fit {encoder.name}: {err}"
        ) from err


def restore_and_check_encoder(ckpt: dict[str, Any], encoder: Any, cfg: Any) -> None:
    """The checkpoint's random encoder weights put back into `encoder` (if it kept them), then
    `check_encoder` of the result against the identity the checkpoint recorded."""
    restore_random_encoder(encoder, ckpt.get("encoder_weights"))
    check_encoder(ckpt.get("encoder"), encoder_identity(encoder), cfg)


def check_encoder(
    saved: dict[str, Any] | None, current: dict[str, Any] | None, cfg: TrainConfig
) -> None:
    """Refuse a frozen encoder whose weights differ from those the policy was trained on.

    `saved` and `current` are `encoder_identity` records (the checkpoint's, the rebuilt
    encoder's). A moved or rewritten weights file, a changed hub file or timm init would
    otherwise give a policy features it has never seen. Unfrozen encoders are restored from the
    checkpoint.
    """
    if saved is None or current is None or saved["trained"]:
        return
    now = current["sha256"]
    if now != saved["sha256"]:
        raise CheckpointError(
            f"the run's encoder {cfg.encoder!r} now loads other weights (sha256 {now[:12]}) "
            f"than the policy was trained on ({saved['name']} from {saved['source']}, sha256 "
            f"{saved['sha256'][:12]}); put the original file back where the run's config says "
            "(mvp train --resume, mvp eval and mvp demos read the encoder from it)"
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
