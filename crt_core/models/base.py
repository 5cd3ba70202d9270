"""The one interface all four methods share, so decoding and validation run any of them without asking which it
is: a model declares what it reads beyond the regions and whether it has a spatial plan as typed attributes of
:class:`CaptionModel` (``needs_grid``, ``needs_source_bin``, ``plan``), and the callers read those, never
``config.method``.

A model sees a :class:`FeatureBatch` and token ids. Decoding is split in two so beam search can be generic:

- ``encode(batch)`` → ``state``: a dict of batch-first tensors (or nested dicts/lists of them) that the decoder
  reads; beam search repeats and reorders it along dim 0.
- ``decode_step(prev_tokens, step, state, cache)`` → ``(logits, cache)``: one incremental step. ``cache`` holds
  the decoder's cached keys/values (Transformers) or carried ``h, c`` (LSTMs), also batch-first; ``None`` at
  step 0.
- ``decode_prefix(state, tokens)`` → logits for every position: the full-prefix recompute, the slow reference
  that the cached path must match, and what teacher forcing uses.
- ``expand_state(state, n)`` and ``reorder_cache(cache, index)``: the two hooks beam search and sampling use
  to run n decoder rows per sample and to follow the surviving beams. The defaults repeat / index every tensor
  on dim 0 (``map_state``); a model may keep per-sample tensors shared by its n rows and reorder a
  preallocated cache in place (CRT does both).

``forward(batch, tokens_in)`` returns a :class:`ModelOutput` with the logits and any auxiliary loss (SAT's
doubly stochastic term, ABEN's attention-branch loss); the training loss (eq. (13)) is computed outside.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import torch
from torch import Tensor, nn

from crt_core.config import ModelConfig
from crt_core.models.spatial_plan import SpatialPlan

# Region roles in the CRB order [targ, dest, cont...] (docs/design.md §1). 0 marks padding.
ROLE_PAD, ROLE_TARGET, ROLE_DESTINATION, ROLE_CONTEXT = 0, 1, 2, 3
ROLE_OF_STREAM = {"target": ROLE_TARGET, "destination": ROLE_DESTINATION, "context": ROLE_CONTEXT}


@dataclass
class FeatureBatch:
    """Model inputs for a batch of samples. Every method reads only the fields it needs."""

    region_feats: Tensor            # (B, R, D)  x_V of [targ, dest, cont_1..cont_N], zero-padded
    region_boxes: Tensor            # (B, R, 4)  x_G normalised xyxy
    region_roles: Tensor            # (B, R)     long, ROLE_* (0 = padding)
    grid: Tensor | None = None      # (B, Hg, Wg, D) whole-image grid features (SAT, ABEN)
    target_feat: Tensor | None = None  # (B, D) pooled target crop (ABEN)
    target_box: Tensor | None = None   # (B, 4) normalised xyxy of the target (ABEN)
    region_kinds: Tensor | None = None  # (B, R) long same-kind labels, -1 none (training with relations="learned")
    plan_labels: Tensor | None = None   # (B,) long 0/1: the reference has a spatial expression (spatial_plan)
    source_bin_feat: Tensor | None = None  # (B, D) the crop of the bin holding the target (source_bin)
    source_bin_box: Tensor | None = None   # (B, 4) its normalised xyxy

    def to(self, device: torch.device | str) -> "FeatureBatch":
        return FeatureBatch(**{f.name: (None if getattr(self, f.name) is None else getattr(self, f.name).to(device))
                               for f in fields(self)})

    def index_select(self, index: Tensor) -> "FeatureBatch":
        return FeatureBatch(**{f.name: (None if getattr(self, f.name) is None
                                        else getattr(self, f.name).index_select(0, index)) for f in fields(self)})

    @property
    def batch_size(self) -> int:
        return self.region_feats.shape[0]


@dataclass
class ModelOutput:
    logits: Tensor                  # (B, T, V)
    aux_loss: Tensor                # scalar, 0 when the method has none
    extras: dict[str, Any] | None = None


def map_state(state: Any, fn) -> Any:
    """Apply ``fn`` to every tensor of a nested state/cache (dicts, lists, tuples)."""
    if isinstance(state, Tensor):
        return fn(state)
    if isinstance(state, dict):
        return {k: map_state(v, fn) for k, v in state.items()}
    if isinstance(state, (list, tuple)):
        return type(state)(map_state(v, fn) for v in state)
    return state


class CaptionModel(nn.Module):
    """Base class of CRT, ORT, SAT and ABEN.

    What a model needs, declared by the model and read by feature batching and decoding:

    - ``needs_grid``: it reads ``FeatureBatch.grid``, the whole-image grid (SAT, ABEN); the others are given
      batches without it (most of a batch's bytes).
    - ``needs_source_bin``: it reads ``FeatureBatch.source_bin_feat/box``, the bin holding the target
      (CRT with ``model.crt.source_bin``).
    - ``plan``: its spatial plan (:class:`~crt_core.models.spatial_plan.SpatialPlan`, CRT with
      ``model.crt.spatial_plan``), or None. A model with a plan puts its 0/1 decision in ``encode(...)["plan"]``,
      and decoding gives it the beam that agrees with it (:mod:`crt_core.decoding.plan`).
    """

    config: ModelConfig
    needs_grid: bool = False
    needs_source_bin: bool = False
    plan: SpatialPlan | None     # set in __init__ (None); a class-level None would hide a registered submodule

    def __init__(self) -> None:
        super().__init__()
        self.plan = None

    def encode(self, batch: FeatureBatch, capture_attention: bool = False) -> dict[str, Any]:
        raise NotImplementedError

    def decode_step(self, prev_tokens: Tensor, step: int, state: dict[str, Any],
                    cache: Any | None) -> tuple[Tensor, Any]:
        """prev_tokens (B,) long at position ``step`` → logits (B, V) for position step+1, new cache."""
        raise NotImplementedError

    def decode_prefix(self, state: dict[str, Any], tokens: Tensor) -> Tensor:
        """tokens (B, T) → logits (B, T, V), without any cache (the reference path)."""
        raise NotImplementedError

    def expand_state(self, state: dict[str, Any], n: int) -> dict[str, Any]:
        """The state for n decoder rows per sample, rows of a sample adjacent (beam search, sampling)."""
        return map_state(state, lambda t: t.repeat_interleave(n, dim=0))

    def reorder_cache(self, cache: Any, index: Tensor) -> Any:
        """The decoder cache with row i taken from row ``index[i]`` (index (rows,) long)."""
        return map_state(cache, lambda t: t.index_select(0, index))

    def aux_loss(self, state: dict[str, Any]) -> Tensor:
        """Auxiliary loss from the last ``decode_prefix`` on this state (0 by default)."""
        return torch.zeros((), device=next(self.parameters()).device)

    def forward(self, batch: FeatureBatch, tokens_in: Tensor) -> ModelOutput:
        state = self.encode(batch)
        logits = self.decode_prefix(state, tokens_in)
        return ModelOutput(logits=logits, aux_loss=self.aux_loss(state))

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters() if p.requires_grad)
