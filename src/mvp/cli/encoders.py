"""`mvp encoders list`: the registered encoder weights; `mvp encoders convert`: re-save a
checkpoint's encoder weights as safetensors (for pickles that hold more than tensors)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Annotated

import tyro

from mvp.runs.checks import check_numbers


@dataclass
class ListConfig:
    """List the registered encoder weights: name, source, input size, feature dim."""

    details: bool = False
    """Also print the architecture, the expected local file and where it was found."""


def main_list(cfg: ListConfig) -> None:
    from mvp.encoders import WEIGHTS, WEIGHTS_DIR_ENV
    from mvp.encoders.weights import safetensors_twin, weights_dirs

    print(f"{'name':<40} {'source':<56} {'input':>5} {'dim':>5}")
    for spec in WEIGHTS.values():
        print(f"{spec.name:<40} {spec.source_text:<56} {spec.input_size:>5} {spec.feature_dim:>5}")
        if cfg.details:
            print(f"    {spec.architecture_text}; mean {spec.mean}, std {spec.std}")
            if spec.local_file_name:
                names = (spec.local_file_name, safetensors_twin(spec.local_file_name))
                found = [
                    os.path.join(d, n)
                    for d in weights_dirs()
                    for n in names
                    if os.path.isfile(os.path.join(d, n))
                ]
                print(f"    local file: {found[0] if found else 'not found'}")
    dirs = os.environ.get(WEIGHTS_DIR_ENV, "")
    print(
        f"\nLocal files are read from ${WEIGHTS_DIR_ENV} ({dirs or 'not set'}) or an explicit path;"
        " hub weights are downloaded only when asked for and no local file is found."
    )


@dataclass
class ConvertConfig:
    """Re-save a checkpoint's encoder weights as safetensors, with architecture and mean/std."""

    src: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="IN")]
    """Checkpoint to read (MVP/MAE pickle, MoCo v3, state dict, safetensors)."""
    dst: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="OUT")]
    """safetensors file to write (name it <stem of src>.safetensors to be found under its name)."""
    name: str = ""
    """Registered weights whose architecture `src` has (default: from its file name, else read
    from the weights)."""
    num_heads: int = 0
    """Head count, for an unregistered file (weights cannot tell; 0: the size's default)."""
    trust: bool = False
    """Unpickle arbitrary Python objects in `src` if its weights need it. Only for a file from a
    source you trust: unpickling can run code."""

    def __post_init__(self) -> None:
        check_numbers(self, non_negative=("num_heads",))


def main_convert(cfg: ConvertConfig) -> None:
    from mvp.encoders import convert_checkpoint

    spec, report = convert_checkpoint(
        cfg.src, cfg.dst, cfg.name or None, cfg.num_heads or None, cfg.trust
    )
    print(f"{report.summary()}\nwrote {cfg.dst} as {spec.name} ({spec.architecture_text})")
