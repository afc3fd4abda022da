"""`mvp pretrain train`: MAE pre-training; `mvp pretrain supervised`: supervised pre-training
(classification); `mvp pretrain visualize`: a reconstruction figure."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

from mvp.pretrain.engine import PretrainConfig, pretrain
from mvp.pretrain.supervised import SupervisedConfig, pretrain_supervised
from mvp.runs.checks import check_numbers


def main_train(cfg: PretrainConfig) -> None:
    summary = pretrain(cfg)
    if int(os.environ.get("RANK", "0")) == 0:  # under torchrun, one summary
        print(json.dumps(summary, indent=2))


def main_supervised(cfg: SupervisedConfig) -> None:
    summary = pretrain_supervised(cfg)
    print(json.dumps(summary, indent=2))


@dataclass
class VisualizeConfig:
    """Write the MVP paper's Figure 3 for a run: masked | reconstruction | original triplets."""

    run: str
    """Pre-training run folder (holds checkpoint.pt)."""
    images: str
    """Images to reconstruct: a folder, a file list, tar shards or one image file."""
    out: str = "mae_reconstructions.png"
    """PNG to write."""
    num_images: int = 8
    """Images shown (the first ones of `images`)."""
    columns: int = 2
    """Triplets per row."""
    seed: int = 0
    """Seed of the random masks."""
    mask_ratio: float = 0.0
    """Fraction of patches removed; 0 takes the run's."""
    paste_visible: bool = True
    """Paste the true visible patches into the reconstruction: no loss trains the output there
    (with the normalised-pixel loss it is noise), so only the masked patches show what the model
    predicts. `--no-paste-visible` shows the raw output, as the MAE paper's figures do."""
    device: str = "cpu"
    """Torch device."""

    def __post_init__(self) -> None:
        check_numbers(self, positive=("num_images", "columns"), ranges={"mask_ratio": (0.0, 0.99)})


def main_visualize(cfg: VisualizeConfig) -> None:
    from mvp.pretrain.visualize import reconstruction_figure

    out = reconstruction_figure(
        cfg.run,
        cfg.images,
        cfg.out,
        cfg.num_images,
        cfg.columns,
        cfg.seed,
        cfg.mask_ratio,
        cfg.paste_visible,
        cfg.device,
    )
    print(f"wrote {out}")
