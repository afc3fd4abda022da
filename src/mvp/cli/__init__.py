"""The `mvp` command line: one subcommand per file, each a typed config and a main().

The command modules import what a command runs inside its main(), not at their top: parsing
`mvp X --help` or running one command must not load (or crash in) what the others need (torch,
timm, MuJoCo, matplotlib). That is the one reason for every function-local import under cli/.
"""

from __future__ import annotations

import contextlib
import faulthandler
import importlib
import io
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

import tyro

from mvp.errors import UserError

# name -> (module, config class, main function, help), or a nested table. Modules are imported
# only for the command that runs: `mvp tasks` must not pay for (or crash in) timm/torchvision.
COMMANDS: dict[str, Any] = {
    "quickstart": (
        "quickstart",
        "QuickstartConfig",
        "main",
        "The whole pipeline at CPU scale: MAE, frozen encoder, PPO from pixels, report.",
    ),
    "tasks": ("tasks", "TasksConfig", "main", "List the registered PixMC tasks."),
    "solve": (
        "solve",
        "SolveConfig",
        "main",
        "Success rate of a task's scripted solver (privileged state, inverse kinematics).",
    ),
    "render": (
        "render",
        "RenderConfig",
        "main",
        "Write a PNG grid of wrist-camera frames and an MP4 of one episode.",
    ),
    "train": ("train", "TrainConfig", "main_train", "Train a PPO controller on a task."),
    "eval": ("train", "EvalConfig", "main_eval", "Evaluate a run's last checkpoint."),
    "demos": {
        "collect": (
            "bc",
            "DemosConfig",
            "main_collect",
            "Demonstrations (pixels, proprio, state, actions) of the scripted solver or of a "
            "state PPO run, as HDF5 shards.",
        ),
    },
    "bc": {
        "train": (
            "bc",
            "BCConfig",
            "main_train",
            "Behaviour cloning on demonstrations, from frozen features or oracle state.",
        ),
        "eval": ("bc", "BCEvalConfig", "main_eval_bc", "Evaluate a BC run in closed loop."),
    },
    "study": {
        "run": ("study", "StudyRunConfig", "main_run", "Run a study file's grid of runs."),
        "status": ("study", "StudyStatusConfig", "main_status", "State of a study's runs."),
        "report": (
            "study",
            "StudyReportConfig",
            "main_report",
            "Best learning rates, curves and rliable aggregates of a study.",
        ),
    },
    "report": {
        "oracle": (
            "report",
            "OracleReportConfig",
            "main_oracle",
            "Results table and per-task figures of oracle-state runs.",
        ),
        "results": (
            "report",
            "ResultsReportConfig",
            "main_results",
            "Write the results page's tables from the run records.",
        ),
    },
    "encoders": {
        "list": ("encoders", "ListConfig", "main_list", "List the registered encoder weights."),
        "convert": (
            "encoders",
            "ConvertConfig",
            "main_convert",
            "Re-save a checkpoint's encoder as safetensors.",
        ),
    },
    "bench": {
        "env": ("bench", "EnvBenchConfig", "main_env", "Env-steps/s of the batched env."),
        "encoder": ("bench", "EncoderBenchConfig", "main_encoder", "Frozen-encoder images/s."),
        "train": (
            "bench",
            "TrainBenchConfig",
            "main_train",
            "Env-steps/s of PPO training next to the env alone.",
        ),
        "pretrain": (
            "bench",
            "PretrainBenchConfig",
            "main_pretrain",
            "MAE pre-training images/s per model size, fp32 and bf16.",
        ),
    },
    "pretrain": {
        "train": ("pretrain", "PretrainConfig", "main_train", "MAE pre-training of a ViT."),
        "supervised": (
            "pretrain",
            "SupervisedConfig",
            "main_supervised",
            "Supervised pre-training of a ViT: image classification.",
        ),
        "visualize": (
            "pretrain",
            "VisualizeConfig",
            "main_visualize",
            "Figure of masked | reconstruction | original triplets.",
        ),
    },
    "data": {
        "frames": ("data", "FramesConfig", "main_frames", "Sample video frames at a fixed fps."),
        "synthetic": (
            "data",
            "SyntheticConfig",
            "main_synthetic",
            "Write a synthetic image set (PIL shapes) for a CPU quick start.",
        ),
        "collect": (
            "data",
            "CollectConfig",
            "main_collect",
            "Render in-domain wrist-camera frames from PixMC tasks for pre-training.",
        ),
    },
}


def _usage(prog: str, table: dict[str, Any]) -> str:
    lines = [f"usage: {prog} COMMAND [--help]", "", "commands:"]
    for name, entry in table.items():
        doc = entry[3] if isinstance(entry, tuple) else "subcommands: " + ", ".join(entry)
        lines.append(f"  {name:<10} {doc}")
    return "\n".join(lines)


def _command(args: list[str]) -> tuple[str, Any]:
    """Pop the command words off `args`: (prog, its COMMANDS entry or the sub-table reached)."""
    table: Any = COMMANDS
    prog = "mvp"
    while isinstance(table, dict) and args and args[0] in table:
        name = args.pop(0)
        prog, table = f"{prog} {name}", table[name]
    return prog, table


def flag_error(argv: Sequence[str]) -> str | None:
    """What `mvp ARGV` would refuse on reading its command and flags (an unknown command or
    flag, a value of the wrong type, settings its config refuses together), without running
    it; None where it would start. How `mvp study run` checks every run before the first."""
    args = list(argv)
    prog, table = _command(args)
    if isinstance(table, dict):
        return f"{prog}: no such command {args[:1]}; choose one of: {', '.join(table)}"
    module_name, config_name, _, doc = table
    module = importlib.import_module(f"mvp.cli.{module_name}")
    out = io.StringIO()
    try:
        with contextlib.redirect_stderr(out), contextlib.redirect_stdout(out):
            tyro.cli(getattr(module, config_name), args=args, prog=prog, description=doc)
    except SystemExit:
        # tyro's message, without its box, its heading, the flag's help and the help pointer
        lines = []
        for line in out.getvalue().splitlines():
            line = line.strip(" │╭╮╰╯─━-|\t")
            if line.startswith(("Argument helptext", "For full helptext")):
                break
            if line and line not in ("Unrecognized options", "Value error", "Parsing error"):
                lines.append(line)
        return f"{prog}: " + " ".join(lines)
    except (UserError, ValueError, OSError) as err:
        return f"{prog}: {err}"
    return None


def main(argv: Sequence[str] | None = None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args or os.environ.get("MVP_DEBUG", "") not in ("", "0")
    args = [a for a in args if a != "--debug"]
    table: Any = COMMANDS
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
    module_name, config_name, main_name, doc = table
    # A crash in native code (a segmentation fault in the OpenGL driver, docs/notes/render-crash.md)
    # prints every Python thread's stack to stderr instead of dying silently.
    if not faulthandler.is_enabled():
        # A stderr without a file descriptor (a notebook's) cannot take it: run without.
        with contextlib.suppress(AttributeError, ValueError, OSError, RuntimeError):
            faulthandler.enable(all_threads=True)
    try:
        # (inside: an import can refuse a setup, e.g. a MUJOCO_GL value MuJoCo does not take)
        module = importlib.import_module(f"mvp.cli.{module_name}")
        run: Callable[[Any], Any] = getattr(module, main_name)
        cfg = tyro.cli(getattr(module, config_name), args=args, prog=prog, description=doc)
        run(cfg)
    except BrokenPipeError:  # the reader went away (`mvp tasks | head`): nothing to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(1) from None
    except (UserError, ValueError, OSError) as err:
        if debug:
            raise
        # A KeyError's str() is its repr: show the message itself.
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        print(f"{prog}: {message} (--debug for the traceback)", file=sys.stderr)
        raise SystemExit(1) from err


__all__ = ["main"]
