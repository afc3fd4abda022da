"""Named encoder weights, timm-style: `arch.tag` → source, architecture, input size, mean/std.

Sources:
- `file`: a local file, found at the `path` given to the loader or as `$MVP_WEIGHTS_DIR/<file_name>`
  (a list of folders, separated like PATH); a `.safetensors` file of the same stem (what
  `mvp encoders convert` writes) is found too. MVP's released checkpoints, MoCo v3's and our own
  MAE checkpoints are such files: their public links are dead or they were never public.
- `hub`: a timm checkpoint on the Hugging Face hub, downloaded only when it is asked for and no
  local file is found first (`$MVP_WEIGHTS_DIR/<timm name>.safetensors`, or `path`).
- `random`: timm's initialisation from a seed; a baseline, and what benchmarks use.
- `package`: a small file shipped inside this package (`mvp/encoders/released/`), checked
  against its SHA-256 when loaded; each one's rebuild command is in docs/encoders.md.

Registering is data, not code: add a `WeightSpec` to `WEIGHTS` with `register_weights`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Literal

from mvp.encoders.vit import describe, meta_vit, parse_arch

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
INCEPTION_MEAN = (0.5, 0.5, 0.5)  # Google's ViT/AugReg checkpoints normalise to [-1, 1]
INCEPTION_STD = (0.5, 0.5, 0.5)
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)

WEIGHTS_DIR_ENV = "MVP_WEIGHTS_DIR"

SourceKind = Literal["file", "hub", "random", "package"]
RELEASED_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "released")
"""Where the `package` weights are."""


@dataclass(frozen=True)
class WeightSpec:
    """One set of weights: where it comes from and how its inputs must look."""

    name: str
    """`arch.tag`, e.g. `vit_small_patch16.mae_hoi`; the arch part names the builder."""
    source: SourceKind
    """`file` (local file), `hub` (timm on the Hugging Face hub, local file first) or `random`."""
    arch_kwargs: dict[str, Any] = field(default_factory=dict)
    """Builder arguments besides the image size (e.g. `num_heads=12`)."""
    input_size: int = 224
    """Image side the weights were trained at (the default encoder size)."""
    mean: tuple[float, float, float] = IMAGENET_MEAN
    """Per-channel mean of the inputs in [0, 1] the weights were trained on."""
    std: tuple[float, float, float] = IMAGENET_STD
    """Per-channel std of those inputs."""
    file_name: str = ""
    """Expected local file name (`file` sources; default `<timm name>.safetensors` for `hub`)."""
    hub_repo: str = ""
    """Hugging Face repository of a `hub` source, e.g. `timm/vit_base_patch16_224.mae`."""
    hub_file: str = "model.safetensors"
    """File in `hub_repo` (timm's format)."""
    timm_name: str = ""
    """timm's `model.tag` for the same weights (an alias of `name`)."""
    description: str = ""
    """Where the weights come from, in a few words."""
    sha256: str = ""
    """SHA-256 of a `package` file, checked when it is loaded."""
    rebuild: str = ""
    """The command that rebuilds a `package` file (benchmarks/release_*.sh), named when the
    shipped file is missing or damaged."""

    def __post_init__(self) -> None:
        parse_arch(self.arch)  # fail at registration, not at first use
        if self.source == "package" and not (self.sha256 and self.rebuild):
            raise ValueError(f"{self.name}: a package entry needs its sha256 and rebuild command")

    @property
    def arch(self) -> str:
        return self.name.split(".", 1)[0]

    @property
    def tag(self) -> str:
        return self.name.split(".", 1)[1]

    @property
    def feature_dim(self) -> int:
        return meta_vit(self.arch, img_size=self.input_size, **self.arch_kwargs).embed_dim

    @property
    def num_heads(self) -> int:
        m = meta_vit(self.arch, img_size=self.input_size, **self.arch_kwargs)
        return m.blocks[0].attn.num_heads

    @property
    def local_file_name(self) -> str:
        if self.file_name or self.source != "hub":
            return self.file_name
        return f"{self.timm_name}.safetensors"

    @property
    def source_text(self) -> str:
        """The source as `mvp encoders list` prints it."""
        if self.source == "hub":
            return f"hub:{self.hub_repo}"
        if self.source in ("file", "package"):
            return f"{self.source}:{self.file_name}"
        return "random"

    @property
    def architecture_text(self) -> str:
        return describe(self.arch, **self.arch_kwargs)


WEIGHTS: dict[str, WeightSpec] = {}


def register_weights(*specs: WeightSpec) -> None:
    for spec in specs:
        if spec.name in WEIGHTS:
            raise ValueError(f"weights {spec.name!r} are already registered")
        WEIGHTS[spec.name] = spec


def find_weights(name: str) -> WeightSpec | None:
    """The spec registered as `name`, or whose timm name (or hub repository) is `name`."""
    if name in WEIGHTS:
        return WEIGHTS[name]
    for spec in WEIGHTS.values():
        if name and name in (spec.timm_name, spec.hub_repo, spec.hub_repo.rpartition("/")[2]):
            return spec
    return None


def spec_for_file_name(file_name: str) -> WeightSpec | None:
    """The file-or-hub spec whose expected local file (or its .safetensors twin) is `file_name`."""
    for spec in WEIGHTS.values():
        expected = spec.local_file_name
        if expected and file_name in (expected, safetensors_twin(expected)):
            return spec
    return None


def safetensors_twin(file_name: str) -> str:
    """`mae_pretrain_hoi_vit_small.pth` → `mae_pretrain_hoi_vit_small.safetensors`."""
    stem = file_name.removesuffix(".tar")
    return os.path.splitext(stem)[0] + ".safetensors"


def weights_dirs() -> list[str]:
    """Folders named by $MVP_WEIGHTS_DIR (PATH-style list), in order."""
    return [d for d in os.environ.get(WEIGHTS_DIR_ENV, "").split(os.pathsep) if d]


# MVP's ViT-S checkpoints were built with 12 heads (head dim 32), not DeiT's 6 (docs/encoders.md).
_MVP_SMALL = {"num_heads": 12}
_CPU_TINY = {"embed_dim": 128, "depth": 4, "num_heads": 4}
"""mvp.pretrain's `cpu_tiny` widths: the released CPU encoders' architecture (patch 8 at 64 px,
or `cpu_tiny_p16`'s patch 16 at 128 px: the `vit_patch{P}` name says which)."""

register_weights(
    # -- random initialisation (timm's init, seeded) ---------------------------------------------
    WeightSpec("vit_tiny_patch16.random", "random", description="random init (timm)"),
    WeightSpec(
        "vit_small_patch16.random", "random", _MVP_SMALL, description="random init, MVP's 12 heads"
    ),
    WeightSpec("vit_base_patch16.random", "random", description="random init (timm)"),
    WeightSpec("vit_large_patch16.random", "random", description="random init (timm)"),
    # -- MVP's released checkpoints (torch pickles, ["model"] is a timm state dict) -------------
    WeightSpec(
        "vit_small_patch16.mae_hoi",
        "file",
        _MVP_SMALL,
        file_name="mae_pretrain_hoi_vit_small.pth",
        description="MVP: MAE on HOI frames (Ego, SS, 100DOH)",
    ),
    WeightSpec(
        "vit_small_patch16.mae_imagenet",
        "file",
        _MVP_SMALL,
        file_name="mae_pretrain_imagenet_vit_small.pth",
        description="MVP: MAE on ImageNet",
    ),
    WeightSpec(
        "vit_small_patch16.sup_imagenet",
        "file",
        _MVP_SMALL,
        file_name="sup_pretrain_imagenet_vit_small.pth",
        description="MVP: supervised ImageNet classification",
    ),
    WeightSpec(
        "vit_base_patch16.mae_egosoup",
        "file",
        file_name="mae_pretrain_egosoup_vit_base.pth",
        description="MVP (real robot): MAE on Ego Soup",
    ),
    WeightSpec(
        "vit_large_patch16.mae_egosoup_256",
        "file",
        input_size=256,
        file_name="mae_pretrain_egosoup_vit_large_256.pth",
        description="MVP (real robot): MAE on Ego Soup at 256 px",
    ),
    # -- MoCo v3 (state_dict under "state_dict", prefix module.base_encoder.; ViT-S has 12 heads)
    WeightSpec(
        "vit_small_patch16.mocov3",
        "file",
        {"num_heads": 12},
        file_name="vit-s-300ep.pth.tar",
        description="MoCo v3 on ImageNet, 300 epochs",
    ),
    WeightSpec(
        "vit_base_patch16.mocov3",
        "file",
        file_name="vit-b-300ep.pth.tar",
        description="MoCo v3 on ImageNet, 300 epochs",
    ),
    # -- our own MAE pretraining (mvp.pretrain's encoder.safetensors, which states its
    # architecture: any size, e.g. the CPU preset, also loads by path alone) --------------------
    WeightSpec(
        "vit_small_patch16.mae_own",
        "file",
        _MVP_SMALL,
        file_name="mae_own_vit_small_patch16.safetensors",
        description="our MAE pretraining (mvp.pretrain, preset vit_small)",
    ),
    # -- shipped with the package --------------------------------------------------------------
    WeightSpec(
        "vit_patch8.mae_pixmc_cpu_tiny",
        "package",
        _CPU_TINY,
        input_size=64,
        file_name="mae_pixmc_cpu_tiny.safetensors",
        rebuild="bash benchmarks/release_mae_pixmc.sh OUT_DIR",
        sha256="c85963ab39e1d0e80e76fb9b641005118667ee101d1487bd5ec266e8f3f08f50",
        description="our MAE (cpu_tiny, 64 px) on 7,680 PixMC wrist frames",
    ),
    WeightSpec(
        "vit_patch16.mae_pixmc_cpu_tiny_128",
        "package",
        _CPU_TINY,
        input_size=128,
        file_name="mae_pixmc_cpu_tiny_128.safetensors",
        rebuild="bash benchmarks/release_mae_pixmc128.sh OUT_DIR",
        sha256="a9ff22245070a811100042587c00f48c4f83edc55bccf150299c12f2b4057c65",
        description="our MAE (cpu_tiny_p16, 128 px, patch 16) on 7,680 PixMC wrist frames",
    ),
    WeightSpec(
        "vit_patch8.mae_tinyimagenet_cpu_tiny",
        "package",
        _CPU_TINY,
        input_size=64,
        file_name="mae_tinyimagenet_cpu_tiny.safetensors",
        rebuild="bash benchmarks/release_mae_tinyimagenet.sh TINY_IMAGENET_DIR OUT_DIR 12",
        sha256="0ff75e2d531b33c93e137fe651022a9e30fd6ad00555a0048d93e75f5008bf26",
        description="our MAE (cpu_tiny, 64 px) on 50,500 real photographs (Tiny ImageNet)",
    ),
    WeightSpec(
        "vit_patch16.sup_tinyimagenet_cpu_tiny_128",
        "package",
        _CPU_TINY,
        input_size=128,
        file_name="sup_tinyimagenet_cpu_tiny_128.safetensors",
        rebuild=(
            "bash benchmarks/release_sup_tinyimagenet.sh TINY_IMAGENET_DIR OUT_DIR 12 cpu_tiny_p16"
        ),
        sha256="f30e86b5dd1ab1a3985eafa574d817f816d2391326b0543e957edc94b9d7a37f",
        description="our supervised ViT (cpu_tiny_p16, 128 px) on Tiny ImageNet's 202 classes",
    ),
    WeightSpec(
        "vit_patch8.mae_synthetic_cpu_tiny",
        "package",
        _CPU_TINY,
        input_size=64,
        file_name="mae_synthetic_cpu_tiny.safetensors",
        rebuild="bash benchmarks/release_mae_synthetic.sh OUT_DIR",
        sha256="5eaf6e3cd6b1c7c6e570ca9c342410e7d7d93633be85a3560dbe0d2f2e5bba0b",
        description="our MAE (cpu_tiny, 64 px) on 7,680 synthetic images of shapes",
    ),
    # -- timm checkpoints on the Hugging Face hub ------------------------------------------------
    WeightSpec(
        "vit_small_patch16.augreg_in21k_ft_in1k",
        "hub",
        mean=INCEPTION_MEAN,
        std=INCEPTION_STD,
        hub_repo="timm/vit_small_patch16_224.augreg_in21k_ft_in1k",
        timm_name="vit_small_patch16_224.augreg_in21k_ft_in1k",
        description="supervised ImageNet-21k → 1k (AugReg)",
    ),
    WeightSpec(
        "vit_base_patch16.clip_openai",
        "hub",
        # OpenAI's CLIP towers use QuickGELU: timm's quickgelu variant has the same weights file.
        {"pre_norm": True, "norm_eps": 1e-5, "act_layer": "quick_gelu"},
        mean=CLIP_MEAN,
        std=CLIP_STD,
        hub_repo="timm/vit_base_patch16_clip_224.openai",
        timm_name="vit_base_patch16_clip_quickgelu_224.openai",
        description="CLIP image tower (OpenAI)",
    ),
    WeightSpec(
        "vit_small_patch14.dinov2_lvd142m",
        "hub",
        {"init_values": 1e-5},
        input_size=518,
        hub_repo="timm/vit_small_patch14_dinov2.lvd142m",
        timm_name="vit_small_patch14_dinov2.lvd142m",
        description="DINOv2 on LVD-142M",
    ),
    WeightSpec(
        "vit_base_patch16.mae_in1k",
        "hub",
        hub_repo="timm/vit_base_patch16_224.mae",
        timm_name="vit_base_patch16_224.mae",
        description="MAE on ImageNet-1k (He et al.)",
    ),
)
