"""The `mvp` command line: one subcommand per file, each a typed config and a main()."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

import tyro


def _commands() -> dict[str, Any]:
    from mvp.cli import bench, data, encoders, pretrain, quickstart, render, solve, tasks, train

    return {
        "quickstart": (
            quickstart.QuickstartConfig,
            quickstart.main,
            "The whole pipeline at CPU scale: MAE, frozen encoder, PPO from pixels, report.",
        ),
        "tasks": (tasks.TasksConfig, tasks.main, "List the registered PixMC tasks."),
        "solve": (
            solve.SolveConfig,
            solve.main,
            "Success rate of a task's scripted solver (privileged state, inverse kinematics).",
        ),
        "render": (
            render.RenderConfig,
            render.main,
            "Write a PNG grid of wrist-camera frames and an MP4 of one episode.",
        ),
        "train": (train.TrainConfig, train.main_train, "Train a PPO controller on a task."),
        "eval": (train.EvalConfig, train.main_eval, "Evaluate a run's last checkpoint."),
        "encoders": encoders.COMMANDS,
        "bench": {
            "env": (bench.EnvBenchConfig, bench.main_env, "Env-steps/s of the batched env."),
            "encoder": (bench.EncoderBenchConfig, bench.main_encoder, "Frozen-encoder images/s."),
            "train": (
                bench.TrainBenchConfig,
                bench.main_train,
                "Env-steps/s of PPO training next to the env alone.",
            ),
            "pretrain": (
                bench.PretrainBenchConfig,
                bench.main_pretrain,
                "MAE pre-training images/s per model size, fp32 and bf16.",
            ),
        },
        "pretrain": {
            "train": (pretrain.PretrainConfig, pretrain.main_train, "MAE pre-training of a ViT."),
            "visualize": (
                pretrain.VisualizeConfig,
                pretrain.main_visualize,
                "Figure of masked | reconstruction | original triplets.",
            ),
        },
        "data": {
            "frames": (data.FramesConfig, data.main_frames, "Sample video frames at a fixed fps."),
            "synthetic": (
                data.SyntheticConfig,
                data.main_synthetic,
                "Write a synthetic image set (PIL shapes) for a CPU quick start.",
            ),
        },
    }


def _usage(prog: str, table: dict[str, Any]) -> str:
    lines = [f"usage: {prog} COMMAND [--help]", "", "commands:"]
    for name, entry in table.items():
        doc = entry[2] if isinstance(entry, tuple) else "subcommands: " + ", ".join(entry)
        lines.append(f"  {name:<10} {doc}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    table: dict[str, Any] = _commands()
    prog = "mvp"
    while isinstance(table, dict):
        if not args or args[0] in ("-h", "--help"):
            print(_usage(prog, table))
            raise SystemExit(0 if args else 2)
        name = args.pop(0)
        if name not in table:
            print(
                f"{prog}: unknown command '{name}'; choose one of: {', '.join(table)}",
                file=sys.stderr,
            )
            raise SystemExit(2)
        prog, table = f"{prog} {name}", table[name]
    config_cls, fn, doc = table
    run: Callable[[Any], Any] = fn
    run(tyro.cli(config_cls, args=args, prog=prog, description=doc))


__all__ = ["main"]
