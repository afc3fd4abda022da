"""What every training run shares, PPO (`mvp train`) and MAE pre-training (`mvp pretrain`) alike:
the run folder (its default name, config and summary files, resume), atomic kind-tagged
checkpoints, the metrics log (JSONL, CSV, TensorBoard), progress bars, the device and
data-parallel setup through torchrun, and the error a non-finite loss raises.

    from mvp.runs import MetricsLog, choose_device, read_checkpoint, write_json

This layer sits under `mvp.rl` and `mvp.pretrain` and imports neither.
"""

from __future__ import annotations

from mvp.runs.checkpoint import CheckpointError, load_checkpoint, save_checkpoint, to_numpy
from mvp.runs.distributed import Dist, all_mean_dict, broadcast_parameters, init_distributed
from mvp.runs.errors import NonFiniteLossError, RunFolderError
from mvp.runs.folder import (
    CHECKPOINT,
    CONFIG,
    SUMMARY,
    check_new_run_dir,
    check_writable,
    choose_device,
    default_run_dir,
    progress_bar,
    read_checkpoint,
    resume_config,
    torch_threads,
    write_json,
)
from mvp.runs.metrics import MetricsLog

__all__ = [
    "CHECKPOINT",
    "CONFIG",
    "CheckpointError",
    "Dist",
    "MetricsLog",
    "NonFiniteLossError",
    "SUMMARY",
    "RunFolderError",
    "all_mean_dict",
    "broadcast_parameters",
    "check_new_run_dir",
    "check_writable",
    "choose_device",
    "default_run_dir",
    "init_distributed",
    "load_checkpoint",
    "progress_bar",
    "read_checkpoint",
    "resume_config",
    "save_checkpoint",
    "to_numpy",
    "torch_threads",
    "write_json",
]
