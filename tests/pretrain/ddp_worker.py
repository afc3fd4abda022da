"""Run by torchrun from test_two_processes_keep_identical_parameters (not collected by pytest)."""

from __future__ import annotations

import os
import sys

import torch

from mvp.pretrain.engine import PretrainConfig, Pretrainer

images, shards, out = sys.argv[1], sys.argv[2], sys.argv[3]
rank = int(os.environ["RANK"])


def run(data: str, name: str) -> None:
    cfg = PretrainConfig(
        data=(data,),
        model="cpu_tiny",
        batch_size=4,
        epochs=2,
        warmup_epochs=0,
        precision="fp32",
        device="cpu",
        num_workers=0,
        threads=1,
        run_dir=os.path.join(out, name),
        progress=False,
        log_every=1,
    )
    trainer = Pretrainer(cfg)
    torch.save(
        {k: v.clone() for k, v in trainer.model.state_dict().items()},
        os.path.join(out, f"{name}_initial_{rank}.pt"),
    )
    trainer.train()
    torch.save(trainer.model.state_dict(), os.path.join(out, f"{name}_params_{rank}.pt"))


run(images, "folder")
# Shards of 6, 5 and 5 images: one rank gets two shards, the other one, so the ranks run out of
# images at different steps and must end each epoch together.
run(shards, "tar")
