"""Dataclass configs and the named profiles.

A config is saved with every checkpoint and every run (``asdict``), so a result always says how it was made.
Profiles (DESIGN section 3):

- ``smoke``: CI and nbval; tiny data and models, seconds to minutes.
- ``default``: the main job (``make paper``) on a 2-core CPU, at most 45 minutes for all notebooks.
- ``paper``: the paper's Table I on real PFN-PIC, 5 seeds; for GPUs.
"""
from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field
from typing import Any

METHODS = ("crt", "ort", "sat", "aben")
STREAMS = ("target", "destination", "context")

# Ablation conditions of the paper's Table III as (X_cont, x_dest, x_targ).
ABLATIONS: dict[str, tuple[str, ...]] = {
    "a": ("context",),
    "b": ("destination",),
    "c": ("target",),
    "d": ("context", "destination"),
    "e": ("context", "target"),
    "f": ("destination", "target"),
    "g": ("context", "destination", "target"),
}


@dataclass
class DataConfig:
    source: str = "synthetic"          # "synthetic" (embedded default) or "pfnpic" (real data under data_root)
    data_root: str = "data/synthetic-default"
    train_images: int = 120            # synthetic en.train images (split into train/valid); sized by measurement
    test_images: int = 20              # synthetic en.validation images, as in PFN-PIC
    image_width: int = 640
    image_height: int = 504
    valid_fraction: float = 0.1
    split_seed: int = 0
    min_freq: int = 2
    max_len: int = 24                  # tokens per instruction, without BOS/EOS
    max_context: int = 30              # N in the paper
    # Context regions (crt_core/features/detector.py): "detector" = all objects of the image, the target among
    # them, as a simulated detector finds them (jittered boxes, misses), top-to-bottom/left-to-right, the same for
    # every target of an image; "annotated_nearest" = the other annotated objects, nearest to the target first.
    context: str = "detector"
    detector_iou: float = 0.85         # mean IoU of a detection with its true box
    detector_miss_rate: float = 0.03   # share of objects the detector misses
    detector_seed: int = 0             # jitter and misses are drawn per (image file, this seed), never per target


@dataclass
class FeatureConfig:
    backbone: str = "efficientnet_lite0"   # "efficientnet_lite0" | "resnet50"
    weights: str | None = None              # path to a weights file; None = the packaged/default weights
    allow_random_weights: bool = False      # only when asked for explicitly; recorded in provenance
    crop_margin: float = 0.1                # fraction of the box size added on each side
    crop_size: int = 224
    grid_size: tuple[int, int] = (448, 448)  # whole-image input (W, H) for SAT/ABEN: 14x14 cells at stride 32 (Xu)
    batch_size: int = 32
    cache_dir: str = "cache/features"


@dataclass
class ModelConfig:
    method: str = "crt"
    streams: tuple[str, ...] = STREAMS
    feat_dim: int = 1280               # backbone output D (1280 EfficientNet-Lite0, 2048 ResNet-50)
    d_model: int = 128
    n_heads: int = 4
    n_enc_layers: int = 2
    n_dec_layers: int = 2
    d_ff: int = 512
    dropout: float = 0.1
    geo_dim: int = 64                  # sinusoidal embedding size of Λ (ORT)
    geo_wave_len: float = 1000.0
    geo_scale: float = 100.0
    displacement_variant: str = "paper"  # "paper" (eq. 3) or "ort" (ORT's released code)
    max_regions: int = 32              # N + 2
    lstm_hidden: int = 256             # SAT / ABEN decoder
    att_dim: int = 256                 # SAT / ABEN soft attention MLP
    embed_dim: int = 128               # SAT / ABEN word embedding
    doubly_stochastic: float = 1.0     # SAT's λ for mean_i (1 - Σ_t α_ti)^2 (mean over cells, as Xu's code)
    aben_att_loss: float = 1.0         # ABEN attention-branch auxiliary loss weight
    aben_box_inputs: bool = False      # ABEN extras not in the published model: target box coords + coverage map
    vocab_size: int = 0                # set from the vocabulary at build time
    max_len: int = 26                  # decoder positions (tokens incl. BOS/EOS)


@dataclass
class TrainConfig:
    lr: float = 5e-4
    betas: tuple[float, float] = (0.9, 0.999)
    batch_size: int = 15
    # The epoch CAP per method (a run stops earlier on its patience rule; crt_core/training/plateau.py).
    epochs: dict[str, int] = field(default_factory=lambda: {"crt": 10, "ort": 20, "sat": 20, "aben": 30})
    aben_max_samples: int | None = None   # the paper trained ABEN on 4,000 samples
    schedule: str = "constant"            # "constant" | "noam" (for methods not in ``method_schedule``)
    method_schedule: dict[str, str] = field(default_factory=lambda: {"ort": "noam"})  # ORT's released recipe
    warmup: int = 10000                   # Noam warm-up steps, unless warmup_fraction is set
    warmup_fraction: float | None = 0.09  # warm-up = this share of the cap's steps (ORT: 20k of ~226k steps)
    grad_clip: float | None = None
    label_smoothing: float = 0.0
    eval_every_samples: int = 3000        # validation interval, unless evals_per_epoch > 0
    evals_per_epoch: float = 0.0          # > 0: validate every ceil(train samples / this) samples
    patience: int | None = None           # stop after this many validations without a new best (None: run to cap)
    min_evals: int = 0                    # never stop on patience before this many validation points
    seed: int = 0
    device: str = "auto"
    bf16: bool | str = False              # False | True | "auto" (on where the device has native bf16: CUDA, AMX/AVX512-BF16)


@dataclass
class DecodeConfig:
    beam_size: int = 3
    max_len: int = 24
    length_penalty: float = 0.0


@dataclass
class Profile:
    name: str
    data: DataConfig
    features: FeatureConfig
    model: ModelConfig
    train: TrainConfig
    decode: DecodeConfig
    seeds: tuple[int, ...] = (0, 1, 2)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# The default profile's plateau rule. PROVISIONAL, not yet calibrated on committed curves: set from issue 10's
# measured 8-epoch CRT (g) run on the old default data (valid CIDEr-D 210 at epoch 1.7, best 238 at 5.4, flat
# after). Recalibrate from validation curves (4 points per epoch) when the new synthetic corpus lands.
DEFAULT_CAPS = {"crt": 8, "ort": 8, "sat": 8, "aben": 8}   # epoch caps
DEFAULT_EVALS_PER_EPOCH = 4.0
DEFAULT_PATIENCE = 6                                       # validations (1.5 epochs) without a new best


def _smoke() -> Profile:
    return Profile(
        name="smoke",
        data=DataConfig(data_root="data/synthetic-smoke", train_images=12, test_images=4,
                        image_width=320, image_height=252, min_freq=1),
        features=FeatureConfig(crop_size=96, grid_size=(160, 128), cache_dir="cache/features"),
        model=ModelConfig(d_model=32, n_heads=2, n_enc_layers=1, n_dec_layers=1, d_ff=64, dropout=0.0,
                          lstm_hidden=48, att_dim=32, embed_dim=32),
        train=TrainConfig(epochs={"crt": 2, "ort": 2, "sat": 2, "aben": 2}, eval_every_samples=200),
        decode=DecodeConfig(beam_size=2, max_len=20),
        seeds=(0,),
    )


def _default() -> Profile:
    """The main job on a 2-core CPU. The paper's 59M models do not fit the CPU budget (DESIGN section 2), so the
    models are small; every method trains to its plateau: validation 4x per epoch (>= 8 points per run), stop
    after ``patience`` validations without a new best, at most ``epochs[method]`` epochs (DEFAULT_CAPS,
    DEFAULT_PATIENCE above: provisional until measured curves are committed)."""
    return Profile(
        name="default",
        data=DataConfig(),
        features=FeatureConfig(),
        model=ModelConfig(),
        train=TrainConfig(epochs={"crt": DEFAULT_CAPS["crt"], "ort": DEFAULT_CAPS["ort"], "sat": DEFAULT_CAPS["sat"],
                                  "aben": DEFAULT_CAPS["aben"]},
                          evals_per_epoch=DEFAULT_EVALS_PER_EPOCH, patience=DEFAULT_PATIENCE, min_evals=8),
        decode=DecodeConfig(),
        seeds=(0, 1, 2),
    )


def _paper() -> Profile:
    """Table I of the paper: Adam(0.9, 0.999), lr 5e-4, batch 15, 10 epochs, 6+6 layers, 8 heads, d 512."""
    return Profile(
        name="paper",
        data=DataConfig(source="pfnpic", data_root="data/pfn-pic", image_width=0, image_height=0, min_freq=1),
        features=FeatureConfig(backbone="resnet50"),
        model=ModelConfig(feat_dim=2048, d_model=512, n_heads=8, n_enc_layers=6, n_dec_layers=6, d_ff=2048,
                          dropout=0.1, lstm_hidden=512, att_dim=512, embed_dim=512),
        # caps = the paper's epochs (CRT 10, ORT/SAT 20, ABEN 30 on 4,000 samples); one validation per epoch
        train=TrainConfig(aben_max_samples=4000, evals_per_epoch=1.0, patience=5, min_evals=8),
        decode=DecodeConfig(),
        seeds=(0, 1, 2, 3, 4),
    )


PROFILES = {"smoke": _smoke, "default": _default, "paper": _paper}


def get_profile(name: str) -> Profile:
    """A fresh copy of a named profile."""
    try:
        return PROFILES[name]()
    except KeyError:
        raise ValueError(f"unknown profile {name!r}; choose one of {sorted(PROFILES)}") from None


def apply_overrides(obj: Any, overrides: list[str]) -> Any:
    """Apply ``section.key=value`` overrides (``--set model.d_model=64``) to a profile or config, in place.

    Values are parsed as JSON when they can be (numbers, lists, true/false/null), else kept as strings.
    """
    import json

    for item in overrides:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected key=value")
        key, raw = item.split("=", 1)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        target = obj
        parts = key.split(".")
        for part in parts[:-1]:
            if not hasattr(target, part):
                raise ValueError(f"--set {item!r}: unknown section {part!r}")
            target = getattr(target, part)
        leaf = parts[-1]
        if not dataclasses.is_dataclass(target) or leaf not in {f.name for f in dataclasses.fields(target)}:
            raise ValueError(f"--set {item!r}: unknown field {key!r}")
        current = getattr(target, leaf)
        if isinstance(current, tuple) and isinstance(value, list):
            value = tuple(value)
        setattr(target, leaf, value)
    return obj
