"""The model's configuration: what every method shares, and one group per method or per set of options.

``ModelConfig``'s own fields are the Transformer and the box geometry that CRT and ORT share, and the sizes every
model has; its defaults are the paper's CRT (Kambara & Sugiura 2021). The groups under it:

- ``crt`` (:class:`CRTAddOns`): this repository's add-ons to CRT, none of them the paper's, all off by default
  (docs/design.md lists them; :mod:`crt_core.models.crt_addons` builds them). The fifth add-on, the signed
  geometry, is the value ``"signed"`` of the shared ``displacement_variant``: ORT sets that field too (``"ort"``,
  its released code), so it is no CRT option;
- ``lstm`` (:class:`LSTMDecoderConfig`): the soft-attention LSTM decoder of SAT and ABEN (Xu et al. 2015);
- ``sat`` (:class:`SATConfig`) and ``aben`` (:class:`ABENConfig`): each baseline's own loss weight and options.

Checkpoints and ``config.json`` files written before these groups hold every field flat in ``model``
(``"relations": "learned"``). :func:`nested_model_dict` reads either form into the nested one; every reader of a
saved config goes through it (``crt_core.training.run_config``). A ``--set`` override must use the new path
(``model.crt.relations=cosine``): the old flat one is refused with the new path, which
:func:`moved_field_message` names.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

MAX_LEN = 24      # most tokens of an instruction, without BOS/EOS (vocabulary, training and every decoder)
STREAMS = ("target", "destination", "context")


@dataclass
class CRTAddOns:
    """This repository's options over the paper's CRT (none is the paper's; the defaults switch every one off)."""

    position_in_crb: bool = False      # each region's box x_G (eq. 2) projected into h_V
    relations: str = "none"            # "none" (the paper), "cosine" or "learned" target-region similarity and the
    #                                    own-detection flag into the CRB (crt_core/models/relations.py)
    relation_dim: int = 64             # the learned same-kind embedding's size (relations="learned")
    same_kind_weight: float = 1.0      # weight of the pairwise same-kind objective (relations="learned")
    spatial_plan: bool = False         # a plan bit "this sentence singles the target out in space" on the first
    #                                    decoder input, predicted from the encoder's target slot
    #                                    (crt_core/models/spatial_plan.py)
    plan_weight: float = 1.0           # weight of the plan head's binary cross-entropy (spatial_plan)
    plan_threshold: float = 0.5        # decoding writes a spatial expression when P(plan) > this (spatial_plan)
    plan_inputs: str = "slot"          # what the plan head reads: "slot" (the encoder's target slot, and the
    #                                    look-alike score with relations) or "score" (the look-alike score alone)
    source_bin: bool = False           # the bin holding the target (its crop, through the destination's
    #                                    projection) added to the target slot, so "in the top left box" is said of
    #                                    the target's own bin (crt_core/models/source_bin.py)


@dataclass
class LSTMDecoderConfig:
    """The sizes of SAT's and ABEN's soft-attention LSTM decoder (crt_core/models/lstm_attention.py)."""

    hidden_dim: int = 256              # the LSTM's hidden and cell state
    att_dim: int = 256                 # the soft attention MLP
    embed_dim: int = 128               # the word embedding (and ABEN's target code)


@dataclass
class SATConfig:
    doubly_stochastic: float = 1.0     # λ of mean_i (1 - Σ_t α_ti)^2 (Xu et al. eq. 14; a mean over cells, as Xu's
    #                                    code)


@dataclass
class ABENConfig:
    att_loss: float = 1.0              # weight of the attention branch's auxiliary loss
    box_inputs: bool = False           # extras not in the published model: target box coordinates + coverage map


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
    displacement_variant: str = "paper"  # "paper" (unnumbered, Λ), "ort" (ORT's released code) or "signed" (ours)
    max_regions: int = 32              # N + 2
    vocab_size: int = 0                # set from the vocabulary at build time
    max_len: int = MAX_LEN + 2         # decoder positions the KV cache holds at first (MAX_LEN words + BOS + EOS;
    #                                    it grows past them, so a longer decode.max_len is safe)
    crt: CRTAddOns = field(default_factory=CRTAddOns)
    lstm: LSTMDecoderConfig = field(default_factory=LSTMDecoderConfig)
    sat: SATConfig = field(default_factory=SATConfig)
    aben: ABENConfig = field(default_factory=ABENConfig)


# A field of the flat ModelConfig (before the groups) → its path under ``model`` now.
MOVED_FIELDS: dict[str, str] = {
    **{name: f"crt.{name}" for name in ("position_in_crb", "relations", "relation_dim", "same_kind_weight",
                                        "spatial_plan", "plan_weight", "plan_threshold", "plan_inputs",
                                        "source_bin")},
    "lstm_hidden": "lstm.hidden_dim", "att_dim": "lstm.att_dim", "embed_dim": "lstm.embed_dim",
    "doubly_stochastic": "sat.doubly_stochastic",
    "aben_att_loss": "aben.att_loss", "aben_box_inputs": "aben.box_inputs",
}


def model_field(model: ModelConfig, path: str) -> Any:
    """The value at ``path`` under ``model``: ``"d_model"``, ``"crt.relations"``."""
    value: Any = model
    for part in path.split("."):
        value = getattr(value, part)
    return value


def with_model_fields(model: ModelConfig, fields: Mapping[str, Any]) -> ModelConfig:
    """A copy of ``model`` with each path of ``fields`` set (``{"crt.relations": "learned", "d_model": 64}``); a
    group it sets a field of is copied too, so ``model`` itself never changes. ValueError for an unknown path."""
    top: dict[str, Any] = {}
    groups: dict[str, dict[str, Any]] = {}
    for path, value in fields.items():
        group, _, name = path.rpartition(".")
        holder = getattr(model, group, None) if group else model
        if "." in group or not dataclasses.is_dataclass(holder) or \
                name not in {f.name for f in dataclasses.fields(holder)}:
            raise ValueError(f"model.{path}: no such field of ModelConfig")
        (groups.setdefault(group, {}) if group else top)[name] = value
    for group, values in groups.items():
        top[group] = dataclasses.replace(getattr(model, group), **values)
    return dataclasses.replace(model, **top)


def nested_model_dict(saved: Mapping[str, Any]) -> dict[str, Any]:
    """A saved ``model`` config (a checkpoint's ``config.model``, a ``config.json``'s ``profile.model``) in the
    nested form of :class:`ModelConfig`, whether it was written flat (before the groups), nested or, by a script
    that set one flat key into a nested config, both. Only the keys it holds: fields it predates stay absent, so a
    comparison can skip them. ValueError when a flat key and its nested place disagree.

    ``{"d_model": 64, "relations": "learned", "lstm_hidden": 32}`` →
    ``{"d_model": 64, "crt": {"relations": "learned"}, "lstm": {"hidden_dim": 32}}``."""
    out: dict[str, Any] = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in saved.items()
                           if k not in MOVED_FIELDS}
    for old, new in MOVED_FIELDS.items():
        if old not in saved:
            continue
        group, name = new.split(".")
        node = out.setdefault(group, {})
        if not isinstance(node, dict):
            raise ValueError(f"model.{group}: expected an object, got {node!r}")
        if name in node and node[name] != saved[old]:
            raise ValueError(f"model.{old}={saved[old]!r} (the old flat field) disagrees with "
                             f"model.{new}={node[name]!r}")
        node[name] = saved[old]
    return out


def moved_field_message(name: str) -> str | None:
    """For a field of the flat ModelConfig that moved into a group (``relations``), the sentence naming its new
    path (``model.relations is now model.crt.relations``); None for any other name."""
    if name not in MOVED_FIELDS:
        return None
    return f"model.{name} is now model.{MOVED_FIELDS[name]} (the model config's groups: crt, lstm, sat, aben)"
