"""Incremental decoding for the Transformer decoder: a preallocated key/value cache and one-query attention.

What a decoding step costs besides its matrix products is memory traffic, so the cache is laid out to move as
little as possible:

- **Preallocated, time-major buffers.** Per decoder layer the self-attention keys and values live in one
  buffer (capacity, 2, rows, H, dk); step t writes position t in place (no ``torch.cat`` of the whole
  prefix). Time-major means the filled prefix ``buf[:t]`` is one contiguous block.
- **Reordering into a spare buffer.** Beam search reorders the rows after every step. With the prefix
  contiguous, ``torch.index_select(buf[:t], 2, index, out=spare[:t])`` does it in one copy and no allocation;
  the two buffers then swap roles (double buffering).
- **Shared cross-attention keys.** The encoder's keys/values (B, H, R, dk) are not repeated for the g rows
  (beams or samples) of a sample: the g queries of a sample attend to them together as one (g, R) problem
  (:func:`grouped_cross_attention`), which reads the keys once instead of g times.

The attention of the new position is written out (q·Kᵀ/√dk, softmax, ·V) rather than handed to
``F.scaled_dot_product_attention``, whose CPU kernel is tuned for long queries; the result is the same
softmax(q Kᵀ/√dk + bias) V the full-prefix path computes (up to float rounding). These functions are only the
attention between the projections: ``MultiHeadAttention.self_attention_step`` / ``cross_attention_step``
(:mod:`.attention`) wrap them in the same W_Q and W^O as the full-prefix forward.
"""
from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from crt_core.models.dropout import dropout


def new_cache(n_layers: int, rows: int, n_heads: int, head_dim: int, capacity: int, like: Tensor
              ) -> dict[str, Any]:
    """An empty cache for ``rows`` decoder rows, room for ``capacity`` positions (it grows when exceeded).

    ``"kv"``: per layer one buffer (capacity, 2, rows, H, dk), keys at [:, 0] and values at [:, 1], so that a
    step writes both with one copy and a reorder moves both with one ``index_select``; ``"spare"``: the buffers
    reorders write into; ``"length"``: positions filled.
    """
    def buffers() -> list[Tensor]:
        return [like.new_empty(capacity, 2, rows, n_heads, head_dim) for _ in range(n_layers)]

    return {"kv": buffers(), "spare": buffers(), "length": 0}


def _grow(cache: dict[str, Any], needed: int) -> None:
    """Double the capacity of every buffer (keeping the filled prefix) until ``needed`` positions fit."""
    capacity = cache["kv"][0].shape[0]
    if needed <= capacity:
        return
    new_capacity = max(needed, 2 * capacity)
    n = cache["length"]
    for name in ("kv", "spare"):
        grown = []
        for buf in cache[name]:
            bigger = buf.new_empty(new_capacity, *buf.shape[1:])
            bigger[:n] = buf[:n]
            grown.append(bigger)
        cache[name] = grown


def write_position(cache: dict[str, Any], layer: int, kv: Tensor) -> tuple[Tensor, Tensor]:
    """Store the new position's keys and values, kv (rows, 2, H, dk), of ``layer`` at index ``cache["length"]``
    → the filled prefixes of keys and values, each (t + 1, rows, H, dk), views (no copy). The caller advances
    ``length`` once per step."""
    t = cache["length"]
    _grow(cache, t + 1)
    buf = cache["kv"][layer]
    buf[t] = kv.transpose(0, 1)
    return buf[: t + 1, 0], buf[: t + 1, 1]


def self_attention_step(q: Tensor, keys: Tensor, values: Tensor, p_drop: float = 0.0,
                        training: bool = False) -> Tensor:
    """The new position's causal self-attention over every position so far: q (rows, H, dk), keys/values
    (t, rows, H, dk) time-major → (rows, H, dk). Batched matrix products over the rows·H heads read the
    time-major buffers through strides (no copy)."""
    t, rows, h, dk = keys.shape
    qf = q.reshape(rows * h, 1, dk)
    kf = keys.permute(1, 2, 3, 0).reshape(rows * h, dk, t)                       # view: strides (dk, 1, rows·H·dk)
    w = torch.softmax(torch.bmm(qf, kf) * (1.0 / math.sqrt(dk)), dim=-1)         # (rows·H, 1, t)
    vf = values.permute(1, 2, 0, 3).reshape(rows * h, t, dk)                      # view
    return torch.bmm(dropout(w, p_drop, training), vf).view(rows, h, dk)


def reorder(cache: dict[str, Any], index: Tensor) -> dict[str, Any]:
    """Row i of the filled prefix ← row ``index[i]``: one copy per layer into the spare buffer, which then
    becomes the live one (double buffering). ``index`` may be longer or shorter than the rows (beam search widens
    its one-row-per-sample first step to k rows per sample): both buffers are then reallocated for the new row
    count. In place; returns the cache."""
    t, rows = cache["length"], index.shape[0]
    if rows != cache["kv"][0].shape[2]:                   # the row count changes (beam search after step 0)
        cache["spare"] = [buf.new_empty(buf.shape[0], 2, rows, *buf.shape[3:]) for buf in cache["kv"]]
    for buf, out in zip(cache["kv"], cache["spare"]):
        torch.index_select(buf[:t], 2, index, out=out[:t])
    cache["kv"], cache["spare"] = cache["spare"], cache["kv"]
    if cache["spare"][0].shape[2] != rows:
        cache["spare"] = [torch.empty_like(buf) for buf in cache["kv"]]
    if "attention" in cache:
        cache["attention"] = cache["attention"].index_select(0, index)
    return cache


def grouped_cross_attention(q: Tensor, keys_t: Tensor, values: Tensor, bias: Tensor | None,
                            has_keys: Tensor | None, p_drop: float = 0.0, training: bool = False,
                            need_weights: bool = True) -> tuple[Tensor, Tensor | None]:
    """Cross-attention of g = rows / B decoder rows per sample over that sample's keys, without repeating them.

    q (B·g, H, dk) with a sample's g rows adjacent; keys_t (B, H, dk, R) (transposed once per encode), values
    (B, H, R, dk); bias (B, 1, 1, R) (padding); has_keys (B, 1, 1, 1) (0 for a sample without any valid
    region) → output (B·g, H, dk), weights (B·g, H, R) (None unless ``need_weights``). ``bias`` / ``has_keys``
    None: no sample has padding / every sample has a key; skipping the + 0 and the · 1 leaves every bit as is.
    """
    rows, h, dk = q.shape
    b, _, _, r = keys_t.shape
    if rows % b:
        raise ValueError(f"grouped_cross_attention: {rows} query rows are not a multiple of {b} samples")
    g = rows // b
    qg = q.view(b, g, h, dk).transpose(1, 2).reshape(b * h, g, dk)               # (B·H, g, dk)
    logits = torch.bmm(qg, keys_t.reshape(b * h, dk, r)).view(b, h, g, r) * (1.0 / math.sqrt(dk))
    if bias is not None:
        logits = logits + bias
    w = torch.softmax(logits, dim=-1)                                              # (B, H, g, R)
    if has_keys is not None:
        w = w * has_keys
    y = torch.bmm(dropout(w, p_drop, training).view(b * h, g, r), values.reshape(b * h, r, dk))
    y = y.view(b, h, g, dk).transpose(1, 2).reshape(rows, h, dk)                  # (B·g, H, dk)
    return y, (w.transpose(1, 2).reshape(rows, h, r) if need_weights else None)
