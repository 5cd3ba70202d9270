"""The listener's network (a comprehension model): given a scene and an instruction, score each annotated object
as the target and each bin as the destination.

Small on purpose (d = 128 by default):

- instruction: word embeddings → bidirectional GRU → masked mean over the words → s (B, d);
- objects: x_V (the pooled crop) and x_G (normalised xyxy) projected and summed, then one Transformer encoder
  layer over the scene's objects (so "the one next to the yellow bottle" can be resolved) → o (B, N, d)
  (``object_boxes=False`` leaves x_G out: a control that cannot know where an object is;
  ``lookalike_offsets=True`` adds where the object's look-alikes lie, :func:`lookalike_offsets`); bins
  likewise from the four bin crops and boxes → b (B, 4, d), no relation layer;
- scores: logit_i = w·tanh(W [o_i; s; o_i ⊙ s]) for the target (masked at padding) and a separate head of the same
  form for the destination. With ``word_attention`` each object reads the sentence its own way: s_i is the
  attention of o_i over the word states, so a word like "left" can count for one candidate and not another.

Its training and loading are in :mod:`crt_core.training.listener`, its input batch in
:mod:`crt_core.features.listener_batch`.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from crt_core.models.activations import tanh
from crt_core.models.dropout import Dropout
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
    word_attention: bool = False  # True: each object attends over the words (its own sentence vector)
    lookalike_offsets: bool = False  # True: each object also sees where its look-alikes are (lookalike_offsets())


LOOKALIKE_FEATURES = 3
LOOKALIKE_TEMPERATURE = 0.05


def lookalike_offsets(feats: Tensor, boxes: Tensor, mask: Tensor, temperature: float = LOOKALIKE_TEMPERATURE
                      ) -> Tensor:
    """Where an object's look-alikes are: for each object i, the similarity-weighted mean signed offset of the
    other objects' box centres, Σ_j w_ij (c_j − c_i) with w_i = softmax_j(cos(x_i, x_j) / T) over the scene's
    other real objects, and the largest cosine. feats (B, N, D), boxes (B, N, 4), mask (B, N) → (B, N, 3).
    A positive x offset means its most similar object lies to its right, so "the left one" is this one."""
    x = torch.nn.functional.normalize(feats.float(), dim=-1)
    sim = x @ x.transpose(1, 2)                                                   # (B, N, N)
    n = feats.shape[1]
    others = mask[:, None, :] & ~torch.eye(n, dtype=torch.bool, device=feats.device)[None]
    logits = (sim / temperature).masked_fill(~others, float("-inf"))
    has_other = others.any(-1, keepdim=True)                                      # (B, N, 1)
    w = torch.softmax(logits.masked_fill(~has_other, 0.0), dim=-1) * has_other    # (B, N, N), 0 without others
    centres = torch.stack([(boxes[..., 0] + boxes[..., 2]) / 2, (boxes[..., 1] + boxes[..., 3]) / 2], -1)
    offsets = centres[:, None, :, :] - centres[:, :, None, :]                     # (B, N, N, 2): c_j − c_i
    mean_offset = (w[..., None] * offsets).sum(2)                                 # (B, N, 2)
    best = sim.masked_fill(~others, -1.0).max(-1, keepdim=True).values            # (B, N, 1)
    return torch.cat([mean_offset, best], -1).to(feats.dtype)


class PairScorer(nn.Module):
    """logit = w·tanh(W [x; s; x ⊙ s]) for every candidate x given the sentence vector s."""

    def __init__(self, d: int) -> None:
        super().__init__()
        self.hidden = nn.Linear(3 * d, d)
        self.out = nn.Linear(d, 1)

    def forward(self, cand: Tensor, s: Tensor) -> Tensor:
        """cand (B, N, d), s (B, d) (one sentence vector) or (B, N, d) (one per candidate) → logits (B, N)."""
        if s.dim() == 2:
            s = s[:, None].expand_as(cand)                               # (B, N, d)
        return self.out(tanh(self.hidden(torch.cat([cand, s, cand * s], dim=-1))))[..., 0]  # (B, N)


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
        self.drop = Dropout(cfg.dropout)
        self.target_head = PairScorer(d)
        self.word_query = nn.Linear(d, d) if cfg.word_attention else None
        self.lookalike = nn.Linear(LOOKALIKE_FEATURES, d) if cfg.lookalike_offsets else None
        self.dest_head = PairScorer(d)

    def encode_words(self, tokens: Tensor) -> tuple[Tensor, Tensor]:
        """tokens (B, L) → BiGRU states h (B, L, d) and the word mask (B, L) bool."""
        h, _ = self.gru(self.drop(self.embed(tokens)))                   # (B, L, d)
        return h, tokens != PAD_ID

    def encode_sentence(self, tokens: Tensor) -> Tensor:
        """tokens (B, L) → s (B, d): masked mean of the BiGRU states."""
        h, mask = self.encode_words(tokens)
        m = mask.float()
        return (h * m[..., None]).sum(1) / m.sum(1, keepdim=True).clamp(min=1.0)

    def object_sentences(self, o: Tensor, h: Tensor, mask: Tensor) -> Tensor:
        """Each object's own reading of the sentence: attention of o (B, N, d) over the words h (B, L, d) →
        (B, N, d), so "the left one" can weigh differently for each candidate."""
        scores = torch.einsum("bnd,bld->bnl", self.word_query(o), h) / h.shape[-1] ** 0.5      # (B, N, L)
        scores = scores.masked_fill(~mask[:, None, :], float("-inf"))
        return torch.softmax(scores, dim=-1) @ h

    def forward(self, tokens: Tensor, obj_feats: Tensor, obj_boxes: Tensor, obj_mask: Tensor, bin_feats: Tensor,
                bin_boxes: Tensor) -> tuple[Tensor, Tensor]:
        """tokens (B, L), obj_feats (B, N, D), obj_boxes (B, N, 4), obj_mask (B, N) bool (True = real),
        bin_feats (B, 4, D), bin_boxes (B, 4, 4) → target logits (B, N) (-inf at padding), dest logits (B, 4)."""
        h, words = self.encode_words(tokens)                            # (B, L, d), (B, L)
        m = words.float()
        s = (h * m[..., None]).sum(1) / m.sum(1, keepdim=True).clamp(min=1.0)   # (B, d)
        o = self.obj_visual(obj_feats)                                   # (B, N, d)
        if self.obj_geo is not None:
            o = o + self.obj_geo(obj_boxes)
        if self.lookalike is not None:
            o = o + self.lookalike(lookalike_offsets(obj_feats, obj_boxes, obj_mask))
        o = self.relate(o, src_key_padding_mask=~obj_mask)               # (B, N, d)
        b = self.bin_visual(bin_feats) + self.bin_geo(bin_boxes)         # (B, 4, d)
        per_object = self.object_sentences(o, h, words) if self.word_query is not None else s
        target = self.target_head(o, per_object).masked_fill(~obj_mask, float("-inf"))
        return target, self.dest_head(b, s)
