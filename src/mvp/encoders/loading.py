"""Reading encoder checkpoints safely and loading them into a ViT, or refusing with a reason.

Formats, told apart by their bytes and then their keys:
- MVP / MAE pickles: `torch.save({"model": state_dict, "args": Namespace, ...})`;
- MoCo v3: `{"state_dict": ...}` with keys `module.base_encoder.*` (plus the momentum encoder and
  predictor, which are dropped);
- safetensors; ours (`mvp encoders convert`, and mvp.pretrain's MAE export, which writes the same
  keys) carry the architecture and mean/std in their metadata, so they load by path alone;
- a plain (timm) state dict, possibly under "state_dict" or with DDP's `module.` prefix.

Pickles are read with `weights_only=True`. MAE-style checkpoints keep an `argparse.Namespace` beside
the weights, which is allowed (the weights-only unpickler rebuilds it from plain values, so it can
run no code); any other Python object is refused with the command that re-saves the file once,
for a file the user trusts: `mvp encoders convert IN OUT --trust`.

Loading is strict about the architecture: embed dim, depth, patch size, MLP width, qkv bias,
class/register tokens, pre-norm and LayerScale must match, every parameter must be present with
its shape, and only keys known to be irrelevant to the encoder (MAE decoder, mask token,
classification heads) are ignored, each listed in the `LoadReport`. Position embeddings are
resampled to the model's patch grid.
"""

from __future__ import annotations

import argparse
import collections
import difflib
import hashlib
import inspect
import json
import logging
import os
import pickle
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import safetensors
import safetensors.torch
import torch
from timm.data import IMAGENET_DEFAULT_MEAN, IMAGENET_DEFAULT_STD
from timm.layers import resample_abs_pos_embed
from timm.models.vision_transformer import VisionTransformer

from mvp.encoders.vit import (
    arch_facts,
    arch_kwargs_from_facts,
    build_vit,
    describe,
    guess_arch,
    meta_vit,
    pos_embed_grid,
    standard_sizes,
    vit,
)
from mvp.encoders.weights import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    RELEASED_DIR,
    WEIGHTS,
    WEIGHTS_DIR_ENV,
    WeightSpec,
    find_weights,
    safetensors_twin,
    spec_for_file_name,
    weights_dirs,
)
from mvp.errors import UserError
from mvp.files import torch_load_weights_only, write_atomic

log = logging.getLogger(__name__)

# Keys a checkpoint may carry that the frozen encoder does not use: the MAE decoder and mask
# token, classification heads (and the pooled-feature norm that feeds them), distillation heads.
IGNORED_KEYS = re.compile(r"^(decoder|mask_token|head\.|head_dist\.|fc_norm\.|pre_logits\.)")
_MOCO_ENCODER = re.compile(r"^(module\.)?base_encoder\.")
# Objects MAE's `save_model` stores beside the weights; safe to rebuild (plain attributes only).
_SAFE_GLOBALS = [argparse.Namespace]
_CHECKPOINT_SUFFIXES = (".pth", ".pt", ".tar", ".bin", ".ckpt", ".safetensors")
# The safetensors metadata format that states the architecture: this module writes and reads it,
# for `mvp encoders convert` and for `mvp pretrain`'s encoder export alike.
METADATA_FORMAT = "mvp.vit_encoder.v1"


class EncoderWeightsError(UserError, RuntimeError):
    """Encoder weights that are missing, unreadable, unsafe to read, or of another architecture."""


@dataclass
class Checkpoint:
    """The encoder state dict read from a file, before it is fitted to a model."""

    path: str
    """The file it was read from."""
    format: str
    """`mvp` (["model"]), `moco`, `safetensors` or `state_dict`."""
    state: dict[str, torch.Tensor]
    """timm-style keys (prefixes removed)."""
    metadata: dict[str, Any] = field(default_factory=dict)
    """Decoded metadata of our safetensors files (architecture, mean/std); else empty."""
    dropped: list[str] = field(default_factory=list)
    """Keys removed while selecting the encoder (MoCo's momentum encoder and predictor)."""


@dataclass
class LoadReport:
    """What a load did: where from, what was ignored, whether the position embedding changed."""

    source: str
    format: str
    loaded: int
    ignored: list[str] = field(default_factory=list)
    pos_embed_resampled: tuple[tuple[int, int], tuple[int, int]] | None = None
    norm_from: str = "norm"
    """The checkpoint's final norm: `norm`, or `fc_norm` (a global-pool ViT: the norm follows
    the patch tokens' mean, so the frozen encoder reads that mean)."""

    def summary(self) -> str:
        text = f"loaded {self.loaded} tensors from {self.source} ({self.format})"
        if self.ignored:
            groups = collections.Counter(_key_group(k) for k in self.ignored)
            text += "; ignored " + ", ".join(f"{g} ({n})" for g, n in groups.items())
        if self.pos_embed_resampled:
            (a, b), (c, d) = self.pos_embed_resampled
            text += f"; position embedding resampled {a}x{b} -> {c}x{d}"
        if self.norm_from != "norm":
            text += f"; final norm from {self.norm_from} (features: the mean of the patch tokens)"
        return text


def _key_group(key: str) -> str:
    parts = key.removeprefix("module.").split(".")
    return parts[0] + (".*" if len(parts) > 1 else "")


def _listing(keys: list[str], limit: int = 8) -> str:
    more = f", ... ({len(keys)} in all)" if len(keys) > limit else ""
    return ", ".join(keys[:limit]) + more


# -- reading files --------------------------------------------------------------------------------
def _sniff(path: str) -> str:
    with open(path, "rb") as f:
        head = f.read(16)
    if head.startswith(b"PK\x03\x04"):
        return "torch-zip"
    # safetensors first: its 8-byte header length may well start with 0x80 (a header of 128,
    # 384, ... bytes), which alone would read as a pickle's first byte.
    header_len = int.from_bytes(head[:8], "little") if len(head) >= 9 else 0
    if head[8:9] == b"{" and 8 + header_len <= os.path.getsize(path):
        return "safetensors"
    if head[:1] == b"\x80":  # pickle protocol >= 2: torch's legacy (pre-1.6) format
        return "torch-legacy"
    raise EncoderWeightsError(
        f"{path}: neither a torch checkpoint nor a safetensors file (corrupt or truncated?)"
    )


def _unsafe_globals(path: str, err: Exception) -> list[str]:
    try:
        return torch.serialization.get_unsafe_globals_in_checkpoint(path)
    except Exception:  # legacy format: fall back to the name in the unpickler's message
        return re.findall(r"GLOBAL ([\w.]+)", str(err))


def _torch_load(path: str, kind: str, trust: bool) -> Any:
    try:
        with torch.serialization.safe_globals(_SAFE_GLOBALS):
            return torch_load_weights_only(path, map_location="cpu", mmap=kind == "torch-zip")
    except pickle.UnpicklingError as err:
        # torch names a global it does not allow "Unsupported global: GLOBAL x", and one of a
        # module it blocks outright (os, subprocess, ...) "unsupported GLOBAL x ... is blocked".
        if "GLOBAL" not in str(err):
            raise EncoderWeightsError(f"{path}: cannot unpickle it (corrupt?): {err}") from err
        if not trust:
            names = ", ".join(_unsafe_globals(path, err)) or "unknown"
            twin = os.path.join(os.path.dirname(path), safetensors_twin(os.path.basename(path)))
            raise EncoderWeightsError(
                f"{path} holds Python objects besides tensors ({names}), which are not loaded "
                "because unpickling them can run arbitrary code. If you trust where the file "
                f"came from, re-save its weights once with\n  mvp encoders convert {path} {twin} "
                "--trust\nand use that file instead (a registered name also finds it in "
                f"${WEIGHTS_DIR_ENV})."
            ) from None
    except Exception as err:  # torch raises many types on a corrupt file (IndexError for some)
        raise EncoderWeightsError(
            f"{path}: cannot read it (corrupt or truncated?): {type(err).__name__}: {err}"
        ) from err
    # Reached only with trust=True (`mvp encoders convert --trust`), on a file the user vouched for.
    return torch.load(path, map_location="cpu", weights_only=False)


def _safetensors_load(path: str) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    try:
        with safetensors.safe_open(path, framework="pt") as f:
            metadata = f.metadata() or {}
        return safetensors.torch.load_file(path), metadata
    except (safetensors.SafetensorError, OSError, ValueError) as err:
        raise EncoderWeightsError(f"{path}: cannot read it (corrupt or truncated?): {err}") from err


def _select_encoder(obj: Any, path: str) -> tuple[dict[str, Any], str, list[str]]:
    """(encoder state dict, format, dropped keys) from an unpickled checkpoint object."""
    if not isinstance(obj, Mapping):
        raise EncoderWeightsError(f"{path} holds a {type(obj).__name__}, not a dict of weights")
    if isinstance(obj.get("model"), Mapping):
        state, fmt = dict(obj["model"]), "mvp"
    elif isinstance(obj.get("state_dict"), Mapping):
        state, fmt = dict(obj["state_dict"]), "state_dict"
    else:
        state, fmt = dict(obj), "state_dict"
    dropped: list[str] = []
    if any(_MOCO_ENCODER.match(k) for k in state):
        fmt = "moco"
        dropped = [k for k in state if not _MOCO_ENCODER.match(k)]
        state = {_MOCO_ENCODER.sub("", k): v for k, v in state.items() if _MOCO_ENCODER.match(k)}
    elif state and all(k.startswith("module.") for k in state):  # saved from a DDP wrapper
        state = {k.removeprefix("module."): v for k, v in state.items()}
    return state, fmt, dropped


MAE_ARCH_KEYS = ("img_size", "patch_size", "embed_dim", "depth", "num_heads", "mlp_ratio")
"""The encoder sizes an MAE's architecture (`mvp.pretrain.mae.MAEArch`) states."""


def mae_arch_metadata(
    arch: Mapping[str, Any],
    description: str,
    mean: Sequence[float] = IMAGENET_MEAN,
    std: Sequence[float] = IMAGENET_STD,
) -> dict[str, Any]:
    """Our file metadata for the encoder of an MAE of architecture `arch` (MAE_ARCH_KEYS): what
    the MAE export writes, and what an MAE run's checkpoint.pt loads with."""
    return {
        "format": METADATA_FORMAT,
        **{k: arch[k] for k in MAE_ARCH_KEYS},
        "mean": list(mean),
        "std": list(std),
        "description": description,
    }


def _mvp_run_metadata(obj: Any) -> dict[str, Any]:
    """The architecture an `mvp pretrain` checkpoint (checkpoint.pt, kind "mae") records, as
    our file metadata, so that it loads with its own head count rather than a guess."""
    if not (isinstance(obj, Mapping) and obj.get("kind") == "mae"):
        return {}
    arch = obj.get("arch")
    if not isinstance(arch, Mapping) or not all(k in arch for k in MAE_ARCH_KEYS):
        return {}
    return mae_arch_metadata(arch, "MAE encoder (mvp pretrain checkpoint)")


def read_checkpoint(path: str | os.PathLike, trust: bool = False) -> Checkpoint:
    """Read the encoder state dict of any supported file (see the module docstring).

    `trust=True` unpickles arbitrary objects if the weights-only reader refuses the file; only
    `mvp encoders convert --trust` passes it.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise EncoderWeightsError(
            f"{path} is a folder, not a weights file; name the file in it (e.g. "
            f"{os.path.join(path, 'encoder.safetensors')} for an `mvp pretrain` run)"
        )
    if not os.path.isfile(path):
        raise EncoderWeightsError(f"no such weights file: {path}")
    kind = _sniff(path)
    metadata: dict[str, Any] = {}
    if kind == "safetensors":
        state, raw_meta = _safetensors_load(path)
        metadata = _decode_metadata(raw_meta, path)
        fmt, dropped = "safetensors", []
    else:
        obj = _torch_load(path, kind, trust)
        state, fmt, dropped = _select_encoder(obj, path)
        metadata = _mvp_run_metadata(obj)
    not_tensors = [k for k, v in state.items() if not isinstance(v, torch.Tensor)]
    if not_tensors:
        raise EncoderWeightsError(
            f"{path}: not a state dict: {_listing(not_tensors)} are not tensors "
            f"(top-level keys it understands: 'model', 'state_dict')"
        )
    return Checkpoint(path, fmt, state, metadata, dropped)


def _check_shapes(
    got: Mapping[str, torch.Tensor], expected: Mapping[str, torch.Tensor], what: str
) -> None:
    """An EncoderWeightsError starting `what` that lists every tensor of another shape."""
    wrong = [
        f"{k} {tuple(got[k].shape)} (expected {tuple(v.shape)})"
        for k, v in expected.items()
        if got[k].shape != v.shape
    ]
    if wrong:
        raise EncoderWeightsError(f"{what}: {_listing(wrong)}")


# -- fitting a state dict to a model --------------------------------------------------------------
def fit_state_dict(
    vit: VisionTransformer, ckpt: Checkpoint, arch_text: str
) -> tuple[dict[str, torch.Tensor], LoadReport]:
    """The checkpoint's tensors for exactly `vit`'s parameters, or an error naming what is wrong.

    Works for a meta-device `vit` too (only shapes are read from it).
    """
    state, expected = ckpt.state, vit.state_dict()
    norm_from = "norm"
    if "norm.weight" in expected and "norm.weight" not in state and "fc_norm.weight" in state:
        # A global-pool ViT (MAE's fine-tuning variant): its final norm follows the pooling.
        norm_from = "fc_norm"
        state = {("norm" + k[7:] if k.startswith("fc_norm.") else k): v for k, v in state.items()}
    try:
        facts = arch_facts(state)
    except ValueError as err:
        raise EncoderWeightsError(f"{ckpt.path}: {err}") from None
    differences = facts.differences(arch_facts(expected))
    if differences:
        raise EncoderWeightsError(
            f"{ckpt.path} is not a checkpoint of {arch_text}: {'; '.join(differences)}. "
            f"It looks like a {guess_arch(facts)}; load it under a name of that architecture, "
            "or by its path alone."
        )
    missing = [k for k in expected if k not in state]
    unknown = [k for k in state if k not in expected and not IGNORED_KEYS.match(k)]
    if missing or unknown:
        parts = [f"missing {_listing(missing)}" if missing else ""]
        parts.append(f"unexpected {_listing(unknown)}" if unknown else "")
        raise EncoderWeightsError(
            f"{ckpt.path} does not fit {arch_text}: " + "; ".join(p for p in parts if p)
        )
    fitted = {k: state[k] for k in expected}
    resampled = None
    if state["pos_embed"].shape != expected["pos_embed"].shape:
        prefix = 0 if vit.no_embed_class else vit.num_prefix_tokens
        try:
            old = pos_embed_grid(state["pos_embed"], prefix)
        except ValueError as err:
            raise EncoderWeightsError(f"{ckpt.path}: {err}") from None
        new = tuple(vit.patch_embed.grid_size)
        fitted["pos_embed"] = resample_abs_pos_embed(
            state["pos_embed"].float(),
            new_size=list(new),
            old_size=list(old),
            num_prefix_tokens=prefix,
        )  # (1, prefix + H * W, D)
        resampled = (old, new)
    _check_shapes(fitted, expected, f"{ckpt.path} does not fit {arch_text}")
    ignored = ckpt.dropped + [k for k in state if k not in expected]
    report = LoadReport(ckpt.path, ckpt.format, len(fitted), ignored, resampled, norm_from)
    return fitted, report


# -- safetensors metadata: the architecture and preprocessing, as JSON values ----------------------
_VIT_PARAMS = inspect.signature(vit).parameters  # the generic builder: every kwarg explicit
_VIT_DEFAULTS = {k: p.default for k, p in _VIT_PARAMS.items() if p.default is not p.empty}


def encode_metadata(spec: WeightSpec, **extra: Any) -> dict[str, str]:
    """Flat keys of the generic `vit` builder, mean/std, and `extra` (e.g. the MAE export's
    preset, step and mask ratio); safetensors metadata holds strings, so each value is JSON."""
    m = meta_vit(spec.arch, img_size=spec.input_size, **spec.arch_kwargs)
    facts = arch_facts(m.state_dict())
    meta = {
        "format": METADATA_FORMAT,
        "arch": "vit",
        "name": spec.name,
        "img_size": spec.input_size,
        "patch_size": facts.patch_size,
        "in_chans": 3,
        "embed_dim": facts.embed_dim,
        "depth": facts.depth,
        "num_heads": m.blocks[0].attn.num_heads,
        "mlp_ratio": facts.mlp_ratio,
        "qkv_bias": facts.qkv_bias,
        "norm_eps": m.norm.eps,
        "act_layer": spec.arch_kwargs.get("act_layer", _VIT_DEFAULTS["act_layer"]),
        "pre_norm": facts.pre_norm,
        "init_values": spec.arch_kwargs.get("init_values"),
        "reg_tokens": facts.reg_tokens,
        "class_token": True,
        "mean": list(spec.mean),
        "std": list(spec.std),
        "description": spec.description,
        **extra,
    }
    return {k: json.dumps(v) for k, v in meta.items()}


def _decode_metadata(raw: Mapping[str, str], path: str) -> dict[str, Any]:
    try:
        meta = {k: json.loads(v) for k, v in raw.items()}
    except json.JSONDecodeError:
        return {}  # someone else's metadata: the architecture is read from the weights
    if meta.get("format") != METADATA_FORMAT:
        return {}
    if meta.get("in_chans", 3) != 3 or not meta.get("class_token", True):
        raise EncoderWeightsError(f"{path}: the encoder needs 3 input channels and a class token")
    return meta


def spec_from_metadata(meta: Mapping[str, Any], tag: str, file_name: str) -> WeightSpec:
    """The spec our metadata describes, named `<arch>.<tag>` (standard sizes by their name)."""
    kwargs = {k: meta[k] for k in _VIT_PARAMS if k in meta and k not in ("img_size", "patch_size")}
    kwargs = {k: v for k, v in kwargs.items() if k not in _VIT_DEFAULTS or v != _VIT_DEFAULTS[k]}
    size = standard_sizes().get((meta["embed_dim"], meta["depth"]))
    if size:  # e.g. vit_small_patch16 with num_heads=12, rather than embed_dim=384, depth=12
        del kwargs["embed_dim"], kwargs["depth"]
        default_heads = meta_vit(f"{size}_patch16", img_size=32).blocks[0].attn.num_heads
        if kwargs["num_heads"] == default_heads:
            del kwargs["num_heads"]
    return WeightSpec(
        f"{size or 'vit'}_patch{meta['patch_size']}.{tag}",
        "file",
        kwargs,
        input_size=int(meta["img_size"]),
        mean=tuple(meta.get("mean", IMAGENET_MEAN)),
        std=tuple(meta.get("std", IMAGENET_STD)),
        file_name=file_name,
        description=meta.get("description", "local file"),
    )


# -- resolving names and files --------------------------------------------------------------------
def hub_download(repo_id: str, filename: str) -> str:
    """Path of the hub file in the local Hugging Face cache, downloading it if needed."""
    from huggingface_hub import hf_hub_download  # only when a hub file is fetched

    return hf_hub_download(repo_id, filename)


def _local_file(spec: WeightSpec, path: str | os.PathLike | None) -> str | None:
    if path is not None:
        if not os.path.isfile(path):
            raise EncoderWeightsError(f"no such weights file for {spec.name}: {os.fspath(path)}")
        return os.fspath(path)
    if spec.source == "package":
        return _package_file(spec)
    names = [spec.local_file_name, safetensors_twin(spec.local_file_name)]
    for folder in weights_dirs():
        for name in names:
            if os.path.isfile(os.path.join(folder, name)):
                return os.path.join(folder, name)
    if spec.source == "hub":
        return None
    looked = (
        f"looked in {WEIGHTS_DIR_ENV}={os.environ[WEIGHTS_DIR_ENV]}"
        if weights_dirs()
        else (f"{WEIGHTS_DIR_ENV} is not set")
    )
    raise EncoderWeightsError(
        f"{spec.name} needs the weights file {spec.file_name!r} ({spec.description}); it was not "
        f"found ({looked}). Pass its path (load_encoder({spec.name!r}, path=...), or --path), "
        f"or set {WEIGHTS_DIR_ENV} to the folder that holds it."
    )


def _package_file(spec: WeightSpec) -> str:
    """The shipped file of a `package` spec, after checking its SHA-256."""

    file = os.path.join(RELEASED_DIR, spec.file_name)
    rebuild = f"rebuild it with `{spec.rebuild}` (docs/encoders.md)"
    if not os.path.isfile(file):
        raise EncoderWeightsError(f"{spec.name}: the shipped file {file} is missing; {rebuild}")
    with open(file, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    if digest != spec.sha256:
        raise EncoderWeightsError(
            f"{spec.name}: {file} has SHA-256 {digest}, not the released {spec.sha256}: the "
            f"file was changed or damaged; restore it from the repository or {rebuild}"
        )
    return file


def _hub_file(spec: WeightSpec) -> str:
    local = f"${WEIGHTS_DIR_ENV}/{spec.local_file_name}"
    try:
        return hub_download(spec.hub_repo, spec.hub_file)
    except ImportError as err:
        reason = f"huggingface_hub is not installed ({err})"
    # Whatever the download raises (offline: LocalEntryNotFoundError; HTTP errors; connection
    # errors of the HTTP client) means the same to the user: no file, and how to give one.
    except Exception as err:
        reason = f"{type(err).__name__}: {err}"
    raise EncoderWeightsError(
        f"could not download {spec.hub_repo}/{spec.hub_file} for {spec.name} from the Hugging "
        f"Face hub ({reason}). Offline? Use a local copy: fetch it where there is network "
        f"(`hf download {spec.hub_repo} {spec.hub_file}`), then save it as {local} or pass its "
        "path (load_encoder(..., path=...), or --path)."
    )


def _looks_like_path(text: str) -> bool:
    return (
        os.sep in text or "/" in text or text.endswith(_CHECKPOINT_SUFFIXES) or os.path.exists(text)
    )


def _unknown_name(name: str) -> EncoderWeightsError:
    close = difflib.get_close_matches(name, list(WEIGHTS), n=3)
    hint = f" Did you mean {', '.join(close)}?" if close else ""
    return EncoderWeightsError(
        f"unknown encoder weights {name!r}.{hint} `mvp encoders list` shows the registered names; "
        "a path to a checkpoint file works too."
    )


def _spec_from_checkpoint(ckpt: Checkpoint, num_heads: int | None) -> WeightSpec:
    """A spec for a file loaded by path alone: from our metadata, else read from the weights."""
    stem = re.sub(r"[^A-Za-z0-9_]+", "_", Path(ckpt.path).name.split(".")[0])
    if ckpt.metadata:
        spec = spec_from_metadata(ckpt.metadata, stem, Path(ckpt.path).name)
        if num_heads:
            spec = replace(spec, arch_kwargs={**spec.arch_kwargs, "num_heads": num_heads})
        return spec
    try:
        facts = arch_facts(ckpt.state)
        prefix = int(facts.class_token) + facts.reg_tokens
        grid = pos_embed_grid(ckpt.state["pos_embed"], prefix)
    except (ValueError, KeyError) as err:
        raise EncoderWeightsError(f"{ckpt.path}: {err}") from None
    arch, kwargs = arch_kwargs_from_facts(facts, grid[0] * facts.patch_size, num_heads)
    input_size = kwargs.pop("img_size")
    if not num_heads:
        heads = meta_vit(arch, img_size=input_size, **kwargs).blocks[0].attn.num_heads
        warnings.warn(
            f"{ckpt.path}: the head count cannot be read from weights; assuming {heads} "
            f"(pass num_heads=..., or load it under its registered name)",
            stacklevel=3,
        )
    return WeightSpec(
        f"{arch}.{stem}",
        "file",
        kwargs,
        input_size,
        file_name=Path(ckpt.path).name,
        description="local file (ImageNet mean/std assumed)",
    )


def _structure(spec: WeightSpec) -> dict[str, Any]:
    m = meta_vit(spec.arch, img_size=spec.input_size, **spec.arch_kwargs)
    return {
        "num_heads": m.blocks[0].attn.num_heads,
        "act_layer": type(m.blocks[0].mlp.act).__name__,
        "norm_eps": m.norm.eps,
    }


def _check_metadata(spec: WeightSpec, ckpt: Checkpoint) -> WeightSpec:
    """Cross-check a registered spec against the architecture a file says it has."""
    if not ckpt.metadata:
        return spec
    stated = _spec_from_checkpoint(ckpt, None)
    mine, theirs = _structure(spec), _structure(stated)
    wrong = [f"{k} {theirs[k]} (expected {mine[k]})" for k in mine if mine[k] != theirs[k]]
    if wrong:
        raise EncoderWeightsError(
            f"{ckpt.path} was saved from a different architecture than {spec.name}: "
            + "; ".join(wrong)
        )
    if (stated.mean, stated.std) != (spec.mean, spec.std):
        warnings.warn(
            f"{ckpt.path} states mean/std {stated.mean}/{stated.std}, {spec.name} "
            f"{spec.mean}/{spec.std}: using the file's",
            stacklevel=3,
        )
        spec = replace(spec, mean=stated.mean, std=stated.std)
    return spec


def resolve_weights(
    name_or_path: str | os.PathLike,
    path: str | os.PathLike | None = None,
    num_heads: int | None = None,
    trust: bool = False,
    read: bool = True,
) -> tuple[WeightSpec, Checkpoint | None]:
    """(spec, checkpoint read from its file; None for random weights) for a name or a path.

    `read=False` (random weights of the same architecture): a registered name's file is not
    looked for, read or downloaded; a file of no registered name is still read, since only it
    says what its architecture is."""
    text = os.fspath(name_or_path)
    spec = find_weights(text)
    if spec is None:
        if not _looks_like_path(text):
            raise _unknown_name(text)
        spec, path = spec_for_file_name(Path(text).name), text
        if spec is None:  # an unregistered file: its architecture comes from the file itself
            ckpt = read_checkpoint(text, trust)
            return _spec_from_checkpoint(ckpt, num_heads), ckpt
    if num_heads and num_heads != spec.num_heads:
        raise ValueError(f"{spec.name} has {spec.num_heads} heads; num_heads={num_heads} given")
    if spec.source == "random" or not read:
        return spec, None
    file = _local_file(spec, path) or _hub_file(spec)
    ckpt = read_checkpoint(file, trust)
    return _check_metadata(spec, ckpt), ckpt


def build_for_spec(spec: WeightSpec, image_size: int | None = None) -> VisionTransformer:
    """The (randomly initialised) architecture of `spec` at `image_size` (default: its own)."""
    return build_vit(spec.arch, img_size=image_size or spec.input_size, **spec.arch_kwargs)


def load_vit(
    name_or_path: str | os.PathLike,
    image_size: int | None = None,
    *,
    path: str | os.PathLike | None = None,
    num_heads: int | None = None,
    seed: int = 0,
    random_weights: bool = False,
) -> tuple[VisionTransformer, WeightSpec, LoadReport]:
    """A ViT with the named (or given) weights, at `image_size` (default: the weights' own).

    `path` points a registered name at its file; `num_heads` is the head count of a file loaded
    by path that does not state it (weights cannot tell); `seed` seeds random weights.
    `random_weights` keeps the architecture (and mean/std) of the named weights or file but
    initialises it at random from `seed` (timm's init): the paper's random-encoder ablation for
    any encoder, e.g. our own MAE's small architecture.
    """
    spec, ckpt = resolve_weights(name_or_path, path, num_heads, read=not random_weights)
    norm_from = "norm"  # a random draw of a global-pool file keeps its readout (see fit_state_dict)
    if ckpt is not None and "fc_norm.weight" in ckpt.state and "norm.weight" not in ckpt.state:
        norm_from = "fc_norm"
    if random_weights:
        ckpt = None
    if ckpt is None:
        # A private RNG stream: the same seed gives the same encoder, and global state is kept.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            vit = build_for_spec(spec, image_size)
        return vit, spec, LoadReport(f"random (seed {seed})", "random", 0, norm_from=norm_from)
    # Built on the meta device and given storage only once the checkpoint fits: no random init
    # (seconds for a ViT-L) for weights about to be overwritten. A strict load fills every
    # tensor (the ViT has parameters only, no buffers).
    with torch.device("meta"):
        vit = build_for_spec(spec, image_size)
    fitted, report = fit_state_dict(
        vit, ckpt, f"{spec.name} ({describe(spec.arch, **spec.arch_kwargs)})"
    )
    vit = vit.to_empty(device="cpu")
    vit.load_state_dict(fitted, strict=True)
    log.info("%s: %s", spec.name, report.summary())
    return vit, spec, report


# -- any timm backbone ----------------------------------------------------------------------------
TIMM_PREFIX = "timm:"
"""`timm:MODEL` names a timm backbone of any family (`timm.list_models()`), e.g. `timm:resnet18`."""
TIMM_IMAGE_SIZE = 224
"""Input side of a `timm:` backbone where the caller names none."""


def load_timm_backbone(
    name: str,
    *,
    path: str | os.PathLike | None = None,
    seed: int = 0,
    random_weights: bool = False,
) -> tuple[torch.nn.Module, tuple[float, ...], tuple[float, ...], LoadReport]:
    """(model without its classifier, mean, std, report) of `timm:MODEL`: weights from `path` (a
    state dict; a classifier in it is ignored) or, with `random_weights`, timm's init from
    `seed`. Nothing is downloaded: give the file."""
    import timm  # the model registry; timm.models (imported above) is its ViT part only

    model_name = name[len(TIMM_PREFIX) :]
    if not timm.is_model(model_name):
        raise EncoderWeightsError(
            f"{name}: timm has no model {model_name!r} (see timm.list_models(), e.g. "
            f"{', '.join(timm.list_models('resnet1*')[:3])})"
        )
    if not random_weights and not path:
        raise EncoderWeightsError(
            f"{name}: give its weights file (--encoder-path FILE: a state dict, .safetensors or "
            ".pth) or ask for random weights (--encoder-random); timm backbones are not "
            "downloaded"
        )
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = timm.create_model(model_name, pretrained=False, num_classes=0)
    cfg = model.pretrained_cfg or {}
    mean = tuple(cfg.get("mean", IMAGENET_DEFAULT_MEAN))
    std = tuple(cfg.get("std", IMAGENET_DEFAULT_STD))
    if random_weights:
        return model, mean, std, LoadReport(f"random (seed {seed})", "random", 0)
    ckpt = read_checkpoint(path)
    expected = model.state_dict()
    state = {k: v for k, v in ckpt.state.items() if k in expected}
    missing = [k for k in expected if k not in state]
    if missing:
        raise EncoderWeightsError(f"{ckpt.path} does not fit {name}: missing {_listing(missing)}")
    _check_shapes(state, expected, f"{ckpt.path} does not fit {name}")
    model.load_state_dict(state, strict=True)
    ignored = ckpt.dropped + [k for k in ckpt.state if k not in expected]
    return model, mean, std, LoadReport(ckpt.path, ckpt.format, len(state), ignored)


# -- writing --------------------------------------------------------------------------------------
def save_encoder_weights(
    path: str | os.PathLike, state: Mapping[str, torch.Tensor], spec: WeightSpec, **extra: Any
) -> None:
    """Write an encoder state dict as safetensors with `spec`'s architecture and mean/std (and
    `extra` metadata), atomically: a temporary file, then a rename.

    Keys the encoder does not use (MAE decoder, heads) are left out; the rest must fit `spec`.
    """
    with torch.device("meta"):
        skeleton = build_for_spec(spec)
    ckpt = Checkpoint(os.fspath(path), "state", {k: v for k, v in state.items()})
    fitted, _ = fit_state_dict(skeleton, ckpt, spec.name)
    tensors = {k: v.detach().to("cpu").contiguous().clone() for k, v in fitted.items()}
    data = safetensors.torch.save(tensors, metadata=encode_metadata(spec, **extra))
    write_atomic(path, lambda f: f.write(data))


def read_encoder_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The decoded metadata of an encoder file this module wrote (`save_encoder_weights`)."""
    with safetensors.safe_open(os.fspath(path), framework="pt") as f:
        raw = f.metadata() or {}
    meta = _decode_metadata(raw, os.fspath(path))
    if not meta:
        raise EncoderWeightsError(
            f"{path} has no {METADATA_FORMAT} metadata: it was not written by mvp (load it by "
            "path or name all the same; the architecture is then read from its weights)"
        )
    return meta


def convert_checkpoint(
    src: str | os.PathLike,
    dst: str | os.PathLike,
    name: str | None = None,
    num_heads: int | None = None,
    trust: bool = False,
) -> tuple[WeightSpec, LoadReport]:
    """Re-save the encoder weights of `src` as safetensors at `dst` (`mvp encoders convert`).

    The architecture comes from `name` (a registered name), else from `src`'s file name if it is a
    registered one, else from the weights (plus `num_heads`).
    """
    spec, ckpt = resolve_weights(name or src, src if name else None, num_heads, trust)
    if ckpt is None:
        raise ValueError(f"{spec.name} are random weights: there is no file to convert")
    with torch.device("meta"):
        skeleton = build_for_spec(spec)
    fitted, report = fit_state_dict(skeleton, ckpt, spec.name)
    save_encoder_weights(dst, fitted, spec)
    return spec, report
