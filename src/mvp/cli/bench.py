"""`mvp bench ...`: throughput benchmarks (code in mvp.bench; scripts in benchmarks/)."""

from __future__ import annotations

from mvp.bench.encoder import EncoderBenchConfig
from mvp.bench.encoder import run as run_encoder
from mvp.bench.env import EnvBenchConfig, run
from mvp.bench.pretrain import PretrainBenchConfig
from mvp.bench.pretrain import run as run_pretrain
from mvp.bench.train import TrainBenchConfig
from mvp.bench.train import run as run_train


def main_env(cfg: EnvBenchConfig) -> None:
    run(cfg)


def main_encoder(cfg: EncoderBenchConfig) -> None:
    run_encoder(cfg)


def main_train(cfg: TrainBenchConfig) -> None:
    run_train(cfg)


def main_pretrain(cfg: PretrainBenchConfig) -> None:
    run_pretrain(cfg)


__all__ = [
    "EncoderBenchConfig",
    "EnvBenchConfig",
    "PretrainBenchConfig",
    "TrainBenchConfig",
    "main_encoder",
    "main_env",
    "main_pretrain",
    "main_train",
]
