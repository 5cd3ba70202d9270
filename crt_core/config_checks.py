"""The range, type and choice checks of a profile (:func:`crt_core.config.validate_profile`), as a table: one row
per config field a run uses, each naming the field and what it must be. A profile that passes them trains,
decodes and scores without failing on a value later (``train.lr=Infinity`` would give "loss is nan" at step 2,
``model.crt.relations='foo'`` would fail after the feature cache is built).

A foundation like :mod:`crt_core.config`, it imports nothing of ours: the choices of the modules that dispatch on
a field are repeated here (tests/test_bad_inputs.py checks that they are the same tuples)."""
from __future__ import annotations

import math
import re
from typing import Any, Callable

Check = tuple[str, Callable[[Any], bool], str]     # (field, predicate on its value, what it must be)

DEVICE_PATTERN = re.compile(r"auto|cpu|cuda(:\d+)?")
CONTEXT_MODES = ("detector", "annotated_nearest")       # crt_core.features.detector.CONTEXT_MODES
BACKBONE_NAMES = ("efficientnet_lite0", "resnet50")      # crt_core.features.backbones.BACKBONES
RELATION_KINDS = ("none", "cosine", "learned")           # crt_core.models.relations.RELATION_KINDS
PLAN_INPUTS = ("slot", "score")                          # crt_core.models.spatial_plan.PLAN_INPUTS
MIN_SYNTH_WIDTH, MIN_SYNTH_HEIGHT = 64, 48       # crt_core.data.synth_scene.default_bin_layout's smallest image


def is_int(v: Any, low: int | None = None) -> bool:
    """An integer (not a bool) >= ``low``."""
    return isinstance(v, int) and not isinstance(v, bool) and (low is None or v >= low)


def is_num(v: Any, low: float = -math.inf, high: float = math.inf, low_open: bool = False,
           high_open: bool = False) -> bool:
    """A finite number (not a bool) in the interval from ``low`` to ``high`` (open at the ends asked for)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return False
    return (v > low if low_open else v >= low) and (v < high if high_open else v <= high)


def optional(pred: Callable[[Any], bool]) -> Callable[[Any], bool]:
    """``pred``, or None."""
    return lambda v: v is None or pred(v)


def one_of(*choices: Any) -> Callable[[Any], bool]:
    return lambda v: isinstance(v, str) and v in choices


def is_bool(v: Any) -> bool:
    return isinstance(v, bool)


def _choice_text(choices: tuple[str, ...]) -> str:
    return "one of " + ", ".join(repr(c) for c in choices)


def _streams_ok(streams: tuple[str, ...]) -> Callable[[Any], bool]:
    return lambda v: (isinstance(v, (tuple, list)) and len(v) >= 1 and len(set(v)) == len(v)
                      and all(s in streams for s in v))


def _per_method(methods: tuple[str, ...], pred: Callable[[Any], bool]) -> Callable[[Any], bool]:
    """A dict of method → a value that passes ``pred``."""
    return lambda v: isinstance(v, dict) and all(k in methods and pred(n) for k, n in v.items())


def _pair(pred: Callable[[Any], bool]) -> Callable[[Any], bool]:
    return lambda v: isinstance(v, (tuple, list)) and len(v) == 2 and all(pred(x) for x in v)


def _table(methods: tuple[str, ...], streams: tuple[str, ...]) -> list[Check]:
    """Every row; ``methods`` and ``streams`` are the config's METHODS and STREAMS."""
    pos, nonneg = (lambda v: is_int(v, 1)), (lambda v: is_int(v, 0))
    weight = lambda v: is_num(v, 0.0)                                   # noqa: E731 - a loss weight
    rows: list[Check] = [
        ("data.source", one_of("synthetic", "pfnpic"), "'synthetic' or 'pfnpic'"),
        ("data.data_root", lambda v: isinstance(v, str) and v.strip() != "", "a folder name"),
        ("data.valid_fraction", lambda v: is_num(v, 0.0, 1.0, True, True), "in (0, 1)"),
        ("data.split_seed", is_int, "an integer"),
        ("data.min_freq", pos, "an integer >= 1"),
        ("data.max_len", pos, "an integer >= 1"),
        ("data.max_context", nonneg, "an integer >= 0"),
        ("data.context", one_of(*CONTEXT_MODES), _choice_text(CONTEXT_MODES)),
        ("data.detector_iou", lambda v: is_num(v, 0.0, 1.0, low_open=True), "in (0, 1]"),
        ("data.detector_miss_rate", lambda v: is_num(v, 0.0, 1.0, high_open=True), "in [0, 1)"),
        ("data.detector_seed", is_int, "an integer"),
        ("features.backbone", one_of(*BACKBONE_NAMES), _choice_text(BACKBONE_NAMES)),
        ("features.weights", optional(lambda v: isinstance(v, str) and v != ""), "a weights file or null"),
        ("features.allow_random_weights", is_bool, "true or false"),
        ("features.crop_margin", lambda v: is_num(v, 0.0), "a number >= 0"),
        ("features.crop_size", pos, "an integer >= 1"),
        ("features.grid_size", _pair(pos), "two integers >= 1 (width, height)"),
        ("features.batch_size", pos, "an integer >= 1"),
        ("features.cache_dir", lambda v: isinstance(v, str) and v != "", "a folder name"),
        ("features.bf16", is_bool, "true or false"),
        ("model.method", one_of(*methods), _choice_text(methods)),
        ("model.streams", _streams_ok(streams), f"a non-empty list of distinct streams of {list(streams)}"),
        ("model.dropout", lambda v: is_num(v, 0.0, 1.0, high_open=True), "in [0, 1)"),
        ("model.geo_wave_len", lambda v: is_num(v, 0.0, low_open=True), "a number > 0"),
        ("model.geo_scale", lambda v: is_num(v, 0.0, low_open=True), "a number > 0"),
        ("model.displacement_variant", one_of("paper", "ort", "signed"), "'paper', 'ort' or 'signed'"),
        ("model.crt.position_in_crb", is_bool, "true or false"),
        ("model.crt.relations", one_of(*RELATION_KINDS), _choice_text(RELATION_KINDS)),
        ("model.crt.relation_dim", pos, "an integer >= 1"),
        ("model.crt.same_kind_weight", weight, "a number >= 0"),
        ("model.crt.spatial_plan", is_bool, "true or false"),
        ("model.crt.plan_weight", weight, "a number >= 0"),
        ("model.crt.plan_threshold", lambda v: is_num(v, 0.0, 1.0), "in [0, 1]"),
        ("model.crt.plan_inputs", one_of(*PLAN_INPUTS), _choice_text(PLAN_INPUTS)),
        ("model.crt.source_bin", is_bool, "true or false"),
        ("model.sat.doubly_stochastic", weight, "a number >= 0"),
        ("model.aben.att_loss", weight, "a number >= 0"),
        ("model.aben.box_inputs", is_bool, "true or false"),
        ("model.vocab_size", nonneg, "an integer >= 0 (set from the vocabulary)"),
        ("train.lr", lambda v: is_num(v, 0.0, low_open=True), "a finite number > 0"),
        ("train.betas", _pair(lambda b: is_num(b, 0.0, 1.0, high_open=True)), "two numbers in [0, 1)"),
        ("train.batch_size", pos, "an integer >= 1"),
        ("train.epochs", _per_method(methods, nonneg), f"integers >= 0 per method of {list(methods)}"),
        ("train.aben_max_samples", optional(pos), "an integer >= 1 or null"),
        ("train.schedule", one_of("constant", "noam"), "'constant' or 'noam'"),
        ("train.method_schedule", _per_method(methods, one_of("constant", "noam")),
         f"'constant' or 'noam' per method of {list(methods)}"),
        ("train.warmup", pos, "an integer >= 1"),
        ("train.warmup_fraction", optional(lambda v: is_num(v, 0.0, 1.0, low_open=True)), "in (0, 1] or null"),
        ("train.grad_clip", optional(lambda v: is_num(v, 0.0, low_open=True)), "a number > 0 or null"),
        ("train.label_smoothing", lambda v: is_num(v, 0.0, 1.0, high_open=True), "in [0, 1)"),
        ("train.eval_every_samples", pos, "an integer >= 1"),
        ("train.evals_per_epoch", lambda v: is_num(v, 0.0), ">= 0 (0: every eval_every_samples)"),
        ("train.patience", optional(pos), "an integer >= 1 or null"),
        ("train.min_evals", nonneg, "an integer >= 0"),
        ("train.blind_patience", optional(pos), "an integer >= 1 or null"),
        ("train.blind_min_evals", optional(nonneg), "an integer >= 0 or null"),
        ("train.method_patience", _per_method(methods, pos), f"integers >= 1 per method of {list(methods)}"),
        ("train.method_min_evals", _per_method(methods, nonneg), f"integers >= 0 per method of {list(methods)}"),
        ("train.average_best_last", is_bool, "true or false"),
        ("train.weight_ema", optional(lambda v: is_num(v, 0.0, 1.0, True, True)), "a decay in (0, 1) or null"),
        ("train.seed", is_int, "an integer"),
        ("train.device", lambda v: isinstance(v, str) and DEVICE_PATTERN.fullmatch(v) is not None,
         "auto, cpu, cuda or cuda:N"),
        ("train.bf16", lambda v: v is True or v is False or v == "auto", "false, true or 'auto'"),
        ("train.checkpoint_every_steps", pos, "an integer >= 1"),
        ("train.checkpoint_every_minutes", optional(lambda v: is_num(v, 0.0, low_open=True)), "> 0 or null"),
        ("train.max_steps", optional(pos), "an integer >= 1 or null"),
        ("train.threads", optional(pos), "an integer >= 1 or null (torch's default)"),
        ("train.parallel_runs", pos, "an integer >= 1"),
        ("decode.beam_size", pos, ">= 1 (1 is greedy)"),
        ("decode.max_len", pos, "an integer >= 1"),
        ("decode.length_penalty", is_num, "a finite number"),
        ("decode.plan_widen_to", optional(pos), "an integer >= 1, or null"),
        ("seeds", lambda v: isinstance(v, (tuple, list)) and len(v) >= 1 and all(is_int(s) for s in v)
         and len(set(v)) == len(v), "a non-empty list of distinct integers"),
    ]
    rows += [(f"model.{name}", pos, "an integer >= 1") for name in (
        "d_model", "n_heads", "d_ff", "feat_dim", "lstm.hidden_dim", "lstm.att_dim", "lstm.embed_dim", "max_len",
        "max_regions", "geo_dim", "n_enc_layers", "n_dec_layers")]
    return rows


def _synthetic_rows() -> list[Check]:
    """The synthetic generator's sizes (a real PFN-PIC folder has its own, and the paper profile sets 0)."""
    return [("data.train_images", lambda v: is_int(v, 2), "an integer >= 2 (train and valid) for synthetic data"),
            ("data.test_images", lambda v: is_int(v, 1), "an integer >= 1 for synthetic data"),
            ("data.image_width", lambda v: is_int(v, MIN_SYNTH_WIDTH),
             f"an integer >= {MIN_SYNTH_WIDTH} px for synthetic data"),
            ("data.image_height", lambda v: is_int(v, MIN_SYNTH_HEIGHT),
             f"an integer >= {MIN_SYNTH_HEIGHT} px for synthetic data")]


def _value(profile: Any, field: str) -> Any:
    obj: Any = profile
    for part in field.split("."):
        obj = getattr(obj, part)
    return obj


def _cross_field_problems(profile: Any) -> list[str]:
    """Values that are each fine but do not go together."""
    m, problems = profile.model, []
    if is_int(m.d_model, 1) and is_int(m.n_heads, 1) and m.d_model % m.n_heads:
        problems.append(f"model.d_model={m.d_model!r}: must be a multiple of model.n_heads={m.n_heads}")
    crt = m.crt
    if crt.spatial_plan is True and crt.plan_inputs == "score" and crt.relations == "none":
        problems.append("model.crt.plan_inputs='score': reads the look-alike score of model.crt.relations; set "
                        "model.crt.relations to 'cosine' or 'learned'")
    if crt.relations == "learned" and is_num(crt.same_kind_weight) and not crt.same_kind_weight > 0:
        problems.append(f"model.crt.same_kind_weight={crt.same_kind_weight!r}: must be > 0 with "
                        f"model.crt.relations='learned' (its embedding is trained by the pairwise objective alone)")
    return problems


def profile_problems(profile: Any, methods: tuple[str, ...], streams: tuple[str, ...]) -> list[str]:
    """Every failed check of ``profile`` (a :class:`crt_core.config.Profile`), each ``field=value: must be ...``;
    empty when it is fine. ``methods`` and ``streams``: the config's METHODS and STREAMS."""
    rows = _table(methods, streams) + (_synthetic_rows() if profile.data.source == "synthetic" else [])
    problems = []
    for field, ok, what in rows:
        value = _value(profile, field)
        try:
            good = bool(ok(value))
        except TypeError:       # a value of a type the check cannot compare: wrong either way
            good = False
        if not good:
            problems.append(f"{field}={value!r}: must be {what}")
    return problems + _cross_field_problems(profile)

