"""The listener's network (a comprehension model): given a scene and an instruction, score each annotated object
as the target and each bin as the destination.

Small on purpose (d = 128 by default):

- instruction: word embeddings → bidirectional GRU → masked mean over the words → s (B, d);
- objects: x_V (the pooled crop) and x_G (normalised xyxy) projected and summed, then one Transformer encoder
  layer over the scene's objects (so "the one next to the yellow bottle" can be resolved) → o (B, N, d)
  (``object_boxes=False`` leaves x_G out: a control that cannot know where an object is); bins
  likewise from the four bin crops and boxes → b (B, 4, d), no relation layer;
- scores: logit_i = w·tanh(W [o_i; s; o_i ⊙ s]) for the target (masked at padding) and a separate head of the same
  form for the destination.

Its training and loading are in :mod:`crt_core.training.listener`, its input batch in
:mod:`crt_core.features.listener_batch`.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from crt_core.tokens import PAD_ID


@dataclass
class ListenerConfig:
    d_model: int = 128
    n_heads: int = 4
    d_ff: int = 256
    dropout: float = 0.1
    epochs: int = 10
    batch_size: int = 64
    lr: float = 1e-3
    seed: int = 0
    num_threads: int | None = 1   # torch threads while training; 1 is ~10x faster than 2 on a busy 2-core CPU
    object_boxes: bool = True     # False: the objects' x_G is not an input (a listener that cannot tell where)


class PairScorer(nn.Module):
    """logit = w·tanh(W [x; s; x ⊙ s]) for every candidate x given the sentence vector s."""

    def __init__(self, d: int) -> None:
        super().__init__()
        self.hidden = nn.Linear(3 * d, d)
        self.out = nn.Linear(d, 1)

    def forward(self, cand: Tensor, s: Tensor) -> Tensor:
        s = s[:, None].expand_as(cand)                                   # (B, N, d)
        return self.out(torch.tanh(self.hidden(torch.cat([cand, s, cand * s], dim=-1))))[..., 0]  # (B, N)


class Listener(nn.Module):
    def __init__(self, vocab_size: int, feat_dim: int, cfg: ListenerConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.cfg, self.vocab_size, self.feat_dim = cfg, vocab_size, feat_dim
        self.embed = nn.Embedding(vocab_size, d, padding_idx=PAD_ID)
        self.gru = nn.GRU(d, d // 2, batch_first=True, bidirectional=True)
        self.obj_visual = nn.Linear(feat_dim, d)
        self.obj_geo = nn.Sequential(nn.Linear(4, d), nn.ReLU(), nn.Linear(d, d)) if cfg.object_boxes else None
        self.bin_visual = nn.Linear(feat_dim, d)
        self.bin_geo = nn.Sequential(nn.Linear(4, d), nn.ReLU(), nn.Linear(d, d))
        self.relate = nn.TransformerEncoderLayer(d, cfg.n_heads, cfg.d_ff, cfg.dropout, batch_first=True)
        self.drop = nn.Dropout(cfg.dropout)
        self.target_head = PairScorer(d)
        self.dest_head = PairScorer(d)

    def encode_sentence(self, tokens: Tensor) -> Tensor:
        """tokens (B, L) → s (B, d): masked mean of the BiGRU states."""
        mask = (tokens != PAD_ID).float()                                # (B, L)
        h, _ = self.gru(self.drop(self.embed(tokens)))                   # (B, L, d)
        return (h * mask[..., None]).sum(1) / mask.sum(1, keepdim=True).clamp(min=1.0)

    def forward(self, tokens: Tensor, obj_feats: Tensor, obj_boxes: Tensor, obj_mask: Tensor, bin_feats: Tensor,
                bin_boxes: Tensor) -> tuple[Tensor, Tensor]:
        """tokens (B, L), obj_feats (B, N, D), obj_boxes (B, N, 4), obj_mask (B, N) bool (True = real),
        bin_feats (B, 4, D), bin_boxes (B, 4, 4) → target logits (B, N) (-inf at padding), dest logits (B, 4)."""
        s = self.encode_sentence(tokens)                                 # (B, d)
        o = self.obj_visual(obj_feats)                                   # (B, N, d)
        if self.obj_geo is not None:
            o = o + self.obj_geo(obj_boxes)
        o = self.relate(o, src_key_padding_mask=~obj_mask)               # (B, N, d)
        b = self.bin_visual(bin_feats) + self.bin_geo(bin_boxes)         # (B, 4, d)
        target = self.target_head(o, s).masked_fill(~obj_mask, float("-inf"))
        return target, self.dest_head(b, s)
