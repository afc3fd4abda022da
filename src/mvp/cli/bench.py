"""`mvp bench ...`: throughput benchmarks (code in mvp.bench; scripts in benchmarks/)."""

from __future__ import annotations

from mvp.bench.env import EnvBenchConfig, run


def main_env(cfg: EnvBenchConfig) -> None:
    run(cfg)


__all__ = ["EnvBenchConfig", "main_env"]
