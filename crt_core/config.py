"""Dataclass configs and the named profiles.

A config is saved with every checkpoint and every run (``asdict``), so a result always says how it was made. The
model's config and its groups (the CRT add-ons, the LSTM decoder, SAT, ABEN) are :mod:`crt_core.model_config`'s;
this module re-exports them.
Profiles (docs/design.md §3):

- ``smoke``: CI and nbval; tiny data and models, seconds to minutes.
- ``default``: the main job (``make paper``) on a 2-core CPU: every notebook and run of the committed results (its
  measured time is the README's generated timing paragraph).
- ``paper``: the paper's Table I on real PFN-PIC, 5 seeds; for GPUs.
"""
from __future__ import annotations

import dataclasses
import json
import types
import typing
from dataclasses import asdict, dataclass, field
from typing import Any

from crt_core.config_checks import profile_problems
from crt_core.errors import UserError
from crt_core.model_config import (MAX_LEN, STREAMS, ABENConfig, CRTAddOns, LSTMDecoderConfig,  # re-exported
                                   ModelConfig, SATConfig, moved_field_message)

METHODS = ("crt", "ort", "sat", "aben")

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
TARGETLESS_METHODS = ("sat", "ort")   # the paper's baselines SAT (the whole image) and ORT (the regions): no target


def sees_target(method: str, streams: tuple[str, ...]) -> bool:
    """Is a model of ``method`` with input ``streams`` told which object to move? SAT and ORT never; CRT (and its
    named variants, ``crt-<name>``) only with the target stream x_targ; ABEN always (its target crop)."""
    if method in TARGETLESS_METHODS:
        return False
    if method == "crt" or method.startswith("crt-"):
        return "target" in streams
    return True


# The defaults that data, decoding, generation and the CLI share: MAX_LEN (most tokens of an instruction, without
# BOS/EOS; defined beside the ModelConfig it sizes, crt_core.model_config) and
BEAM_SIZE = 3     # beam search's default width (evaluation, ``crt generate``, the primers)
# A spatial-plan model's second search: the samples none of whose BEAM_SIZE beams agrees with the model's plan are
# searched again with this many beams (plan_consistent_beam_search). Why 16: docs/decisions.md.
PLAN_WIDEN_TO = 16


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
    max_len: int = MAX_LEN             # tokens per instruction, without BOS/EOS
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
    bf16: bool = False                      # backbone under bf16 autocast, channels_last (AMX CPUs, GPUs); the
    #                                         features then differ by bf16 rounding, so the cache key includes it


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
    # A run that sees no target (SAT, ORT, CRT (a), (b), (d)) can only say what fits every object of a scene, so
    # it collapses to a few sentences within its first validations: these replace patience and min_evals for it
    # (None: the same rule as every run). Its row says so (crt_core.report.blind_rows).
    blind_patience: int | None = None
    blind_min_evals: int | None = None
    # Per method, in place of patience / min_evals for the runs that see the target (ABEN's curve stays low for
    # its first epochs and then climbs, so a short patience would judge it there; docs/decisions.md)
    method_patience: dict[str, int] = field(default_factory=dict)
    method_min_evals: dict[str, int] = field(default_factory=dict)
    # At the end, average best.pt's weights with the final ones and keep the average as best.pt when validation
    # scores it higher (crt_core.training.weight_average; the variant best sets it)
    average_best_last: bool = False
    # An exponential moving average of the weights, updated after every optimiser step with this decay (None:
    # none); validation, best.pt and the final weights are then the average's (crt_core.training.weight_average)
    weight_ema: float | None = None
    seed: int = 0
    device: str = "auto"
    bf16: bool | str = False              # False | True | "auto" (CUDA: on; CPU: where crt bench measured a gain,
    #                                       unmeasured: AMX-BF16 only; crt_core.training.bf16_auto)
    checkpoint_every_steps: int = 200          # last.pt every N optimiser steps (and at the end) ...
    checkpoint_every_minutes: float | None = None   # ... and/or every M minutes of training, whichever comes first
    max_steps: int | None = None          # hard cap on optimiser steps (dry runs and GPU checks; None: no cap)
    threads: int | None = None            # torch CPU threads per run (None: torch's default); results depend on it
    parallel_runs: int = 1                # runs of a grid trained at once, one process each
                                          # (crt_core.experiments.parallel_runs)


@dataclass(kw_only=True)
class DecodeConfig:
    """How a run's sentences are searched (validation, the test evaluation); ``crt generate``'s
    :class:`crt_core.experiments.generate.Decoding` extends it with the method, sampling and reranking.
    Keyword-only, so a subclass can put its own fields first."""

    beam_size: int = BEAM_SIZE
    max_len: int = MAX_LEN                      # most words per sentence, without BOS/EOS (as data.max_len)
    length_penalty: float = 0.0
    plan_widen_to: int | None = PLAN_WIDEN_TO   # a spatial-plan model: re-search the samples no beam of which
    #                                             agrees with the plan with this many beams (decoding.plan
    #                                             .plan_consistent_beam_search); None, or <= beam_size: off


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


# The default profile's stopping rule: validate DEFAULT_EVALS_PER_EPOCH times an epoch and stop after
# DEFAULT_PATIENCE validations without a new best (ABEN: DEFAULT_METHOD_PATIENCE, after at least
# DEFAULT_METHOD_MIN_EVALS). A run that sees the target stops on that rule at its plateau; DEFAULT_CAPS[method] is
# only a safety net, set well past each method's measured plateau (results/experiments/plateau/). ABEN trains on
# DEFAULT_ABEN_SAMPLES training samples, as the paper's recipe does. The measurements: docs/decisions.md.
DEFAULT_CAPS = {"crt": 20, "ort": 2, "sat": 2, "aben": 30}   # epoch caps (ABEN: the paper's 30)
DEFAULT_EVALS_PER_EPOCH = 8.0
DEFAULT_PATIENCE = 20                                      # validations (2.5 epochs) without a new best
DEFAULT_METHOD_PATIENCE = {"aben": 24}                     # 3 epochs: ABEN's curve dips before it climbs
DEFAULT_METHOD_MIN_EVALS = {"aben": 48}                    # 6 epochs
DEFAULT_ABEN_SAMPLES = 4000                                # the paper's (Section V-B)
# The runs that see no target (SAT, ORT, CRT (a), (b), (d); sees_target above) stop after DEFAULT_BLIND_PATIENCE
# validations without a new best, at least DEFAULT_BLIND_MIN_EVALS in all (why: docs/decisions.md).
DEFAULT_BLIND_PATIENCE = 4
DEFAULT_BLIND_MIN_EVALS = 4


def _smoke() -> Profile:
    return Profile(
        name="smoke",
        data=DataConfig(data_root="data/synthetic-smoke", train_images=12, test_images=4,
                        image_width=320, image_height=252, min_freq=1),
        features=FeatureConfig(crop_size=96, grid_size=(160, 128), cache_dir="cache/features"),
        model=ModelConfig(d_model=32, n_heads=2, n_enc_layers=1, n_dec_layers=1, d_ff=64, dropout=0.0,
                          lstm=LSTMDecoderConfig(hidden_dim=48, att_dim=32, embed_dim=32)),
        train=TrainConfig(epochs={"crt": 2, "ort": 2, "sat": 2, "aben": 2}, eval_every_samples=200,
                          checkpoint_every_steps=5),
        decode=DecodeConfig(beam_size=2, max_len=20),
        seeds=(0,),
    )


def _default() -> Profile:
    """The main job on a 2-core CPU. The paper's 59M models do not fit the CPU budget (docs/design.md §2), so the
    models are small; validation DEFAULT_EVALS_PER_EPOCH (8) times an epoch (at least ``min_evals`` points per run),
    stop after ``patience`` validations without a new best (ABEN: its own), at most ``epochs[method]`` epochs
    (DEFAULT_CAPS above, a safety net past each plateau; ABEN on the paper's 4,000 samples; why these values:
    docs/decisions.md).
    Two runs train at once, one torch thread each (crt_core.experiments.parallel_runs)."""
    return Profile(
        name="default",
        data=DataConfig(),
        features=FeatureConfig(),
        model=ModelConfig(),
        train=TrainConfig(epochs={"crt": DEFAULT_CAPS["crt"], "ort": DEFAULT_CAPS["ort"], "sat": DEFAULT_CAPS["sat"],
                                  "aben": DEFAULT_CAPS["aben"]},
                          evals_per_epoch=DEFAULT_EVALS_PER_EPOCH, patience=DEFAULT_PATIENCE, min_evals=8,
                          blind_patience=DEFAULT_BLIND_PATIENCE, blind_min_evals=DEFAULT_BLIND_MIN_EVALS,
                          method_patience=dict(DEFAULT_METHOD_PATIENCE),
                          method_min_evals=dict(DEFAULT_METHOD_MIN_EVALS), aben_max_samples=DEFAULT_ABEN_SAMPLES,
                          threads=1, parallel_runs=2),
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
                          dropout=0.1, lstm=LSTMDecoderConfig(hidden_dim=512, att_dim=512, embed_dim=512)),
        # caps = the paper's epochs (CRT 10, ORT/SAT 20, ABEN 30 on 4,000 samples); one validation per epoch
        train=TrainConfig(aben_max_samples=4000, evals_per_epoch=1.0, patience=5, min_evals=8),
        decode=DecodeConfig(),
        seeds=(0, 1, 2, 3, 4),
    )


PROFILES = {"smoke": _smoke, "default": _default, "paper": _paper}

# PFN-PIC's size (docs/design.md §2): 1,180 images, en.train 1,160 (split 90/10 into train/valid by image) and
# en.validation 20 (the test set); 1,245 x 982 px as in the one real scene we have (reference/).
PAPER_SCALE = {"images": 1180, "test_images": 20, "width": 1245, "height": 982}


def paper_scale_data(images: int = PAPER_SCALE["images"], width: int = PAPER_SCALE["width"],
                     height: int = PAPER_SCALE["height"], data_root: str | None = None) -> DataConfig:
    """The synthetic data at PFN-PIC's size (``crt data synth --profile paper-scale``): ``images`` in all, 20 of
    them the test split (fewer when ``images`` < 40: a quarter), the rest en.train; the paper profile's
    ``min_freq`` 1. ``data_root`` defaults to ``data/synthetic-paper-scale-<images>``."""
    if images < 3:
        raise UserError(f"--images: need at least 3 images (train, valid and test), got {images}")
    if width < 64 or height < 64:
        raise UserError(f"--width/--height: images of at least 64 x 64 px, got {width} x {height}")
    test = PAPER_SCALE["test_images"] if images >= 40 else max(1, images // 4)
    root = data_root or f"data/synthetic-paper-scale-{images}"
    return DataConfig(data_root=root, train_images=images - test, test_images=test, image_width=width,
                      image_height=height, min_freq=1)


def get_profile(name: str) -> Profile:
    """A fresh copy of a named profile."""
    try:
        return PROFILES[name]()
    except KeyError:
        raise UserError(f"unknown profile {name!r}; choose one of {sorted(PROFILES)}") from None


def _coerce(item: str, key: str, value: Any, current: Any, hint: Any) -> Any:
    """``value`` (parsed from ``--set``) as the field's type, or ValueError naming the option and the type."""
    args = typing.get_args(hint)
    optional = type(None) in args or current is None
    if value is None:
        if optional:
            return None
        raise UserError(f"--set {item!r}: {key} cannot be null")

    is_union = typing.get_origin(hint) in (typing.Union, types.UnionType)   # not tuple[int, ...]'s args
    choices = tuple(typing.get_origin(a) or a for a in args if a is not type(None)) if is_union else ()
    if len(choices) > 1:     # a union such as ``bool | str``: any of its types; validate_profile checks the value
        if not isinstance(value, choices):
            raise UserError(f"--set {item!r}: {key} must be one of the types {[c.__name__ for c in choices]}, "
                             f"got {value!r}")
        return value
    base = type(current) if current is not None else next((a for a in args if a is not type(None)), str)
    base = typing.get_origin(base) or base
    if base is bool:
        if not isinstance(value, bool):
            raise UserError(f"--set {item!r}: {key} must be true or false, got {value!r}")
        return value
    if base is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserError(f"--set {item!r}: {key} must be an integer, got {value!r}")
        return value
    if base is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UserError(f"--set {item!r}: {key} must be a number, got {value!r}")
        return float(value)
    if base is str:
        if not isinstance(value, str):
            value = json.dumps(value)   # e.g. data.data_root=2024 stays the folder name "2024"
        return value
    if base is tuple:
        if not isinstance(value, list):
            raise UserError(f"--set {item!r}: {key} must be a JSON list, got {value!r}")
        return tuple(value)
    if base is dict and not isinstance(value, dict):
        raise UserError(f"--set {item!r}: {key} must be a JSON object, got {value!r}")
    return value


def apply_overrides(obj: Any, overrides: list[str]) -> Any:
    """Apply ``section.key=value`` overrides (``--set model.d_model=64``) to a profile or config, in place.

    Values are parsed as JSON when they can be (numbers, lists, true/false/null), else kept as strings, and must
    fit the field's type (``train.lr=abc`` and ``train.batch_size=1.5`` are errors naming the option); a profile
    is then checked by :func:`validate_profile`. A field of a model config group is set by its path
    (``model.crt.relations=cosine``, ``model.lstm.hidden_dim=64``); a field's flat name from before the groups
    (``model.relations``) is a UserError naming the new path, and so is a whole group (``model.crt={...}``).
    """
    for item in overrides:
        if "=" not in item:
            raise UserError(f"--set {item!r}: expected key=value")
        key, raw = item.split("=", 1)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        target = obj
        parts = key.split(".")
        for part in parts[:-1]:
            if not hasattr(target, part):
                raise UserError(f"--set {item!r}: unknown section {part!r}")
            target = getattr(target, part)
        leaf = parts[-1]
        moved = moved_field_message(leaf) if isinstance(target, ModelConfig) else None
        if moved:
            raise UserError(f"--set {item!r}: {moved}")
        if not dataclasses.is_dataclass(target) or leaf not in {f.name for f in dataclasses.fields(target)}:
            raise UserError(f"--set {item!r}: unknown field {key!r}")
        if dataclasses.is_dataclass(getattr(target, leaf)):
            names = ", ".join(f.name for f in dataclasses.fields(getattr(target, leaf)))
            raise UserError(f"--set {item!r}: {key} is a group of fields; set one of them ({key}.NAME, NAME one of "
                            f"{names})")
        hint = typing.get_type_hints(type(target)).get(leaf)
        setattr(target, leaf, _coerce(item, key, value, getattr(target, leaf), hint))
    if isinstance(obj, Profile):
        validate_profile(obj)
    return obj


def validate_profile(profile: Profile) -> Profile:
    """Range, type and choice checks of every config field a run uses (the table of
    :mod:`crt_core.config_checks`), before any work starts; one UserError listing each failed field
    (``model.crt.relations='foo': must be one of 'none', 'cosine', 'learned'``)."""
    problems = profile_problems(profile, METHODS, STREAMS)
    if problems:
        raise UserError(f"profile {profile.name!r}: " + "; ".join(problems))
    return profile
