"""ABEN: the attention branch encoder-decoder network (Ogura et al., RA-L 2020), the paper's second baseline.

No code was released; this is a re-implementation from the published description (an attention branch in the
style of ABN, Fukui et al. CVPR 2019, that produces a visual attention map modulating the image feature map, is
trained with its own loss and feeds an LSTM decoder). Every choice below is ours unless marked as published.

Inputs (docs/design.md §5), as published: the target crop's pooled feature ``batch.target_feat`` (B, D) and the
whole image's grid ``batch.grid`` (B, Hg, Wg, D). **No destination input** (published: ABEN does not see the
destination). ``ModelConfig.aben.box_inputs`` (default False, not published) adds the target's normalised box
``batch.target_box`` (B, 4) xyxy to the target code and the box-coverage map to the branch; runs record which
(``training.run_config.model_inputs``).

Attention branch (ABN-style, 1x1 convolutions written as per-cell linear layers over the L = Hg·Wg cells):

1. Target code t = tanh(W_t target_feat + b) (with box inputs: W_t [target_feat; target_box]), size
   E = ModelConfig.lstm.embed_dim.
2. (box inputs only) Box map m_i ∈ [0, 1]: the fraction of grid cell i covered by the target box (a location
   prior; :func:`box_coverage_map`).
3. Branch hidden map u_i = ReLU(W_u [a_i; t] + b) (with box inputs [a_i; t; m_i]), size A = ModelConfig.lstm.att_dim:
   a 1x1 conv over the grid conditioned on the target code.
4. Word maps k_i = W_k u_i, one channel per vocabulary word (ABN's K class channels, K = V here).
5. Bag-of-words logits s = GAP_i(k_i) (B, V) (ABN's global average pooling to class scores).
6. Attention map M_i = σ(w_M^T k_i + b_M) (B, L) (ABN: a 1x1 conv of the K-channel map to one channel + σ).
   ABN's BatchNorm layers are left out (small batches, and eval-mode equality of cached/uncached decoding).
7. Modulated feature map a'_i = a_i ⊙ (1 + M_i) (ABN's residual attention mechanism).

Attention-branch loss (``aux_loss``): multi-label binary cross-entropy between s and the instruction's bag of
words y ∈ {0, 1}^V (1 for every vocabulary word that occurs in the input tokens, special tokens <pad>, <bos>,
<eos> and <unk> excluded), **summed over the vocabulary and averaged over the batch** (the same per-sample scale
as the caption NLL of the CRT paper's eq. (13)), times ModelConfig.aben.att_loss. The bag of words comes from the tokens
given to ``decode_prefix`` (teacher forcing input, which holds every word of the sentence), stored in ``state["aux"]``;
so the base class's ``forward`` (encode → decode_prefix → aux_loss) returns it with no extra argument. The word-
map bias starts at ``BOW_BIAS_INIT`` = −4 (p ≈ 0.018) so the V-term sum does not swamp the caption loss early.

Decoder (perception branch): the same soft-attention LSTM as SAT (:mod:`.lstm_attention`: tanh-MLP attention,
f_β gate, deep output layer) attending over the modulated map a'_i, with the target code fused twice:

- h_0, c_0 = tanh MLPs over [mean_i a'_i; t];
- each step's LSTM input is [E y_{t-1}; ẑ_t; t].

No doubly stochastic term (none is published for ABEN). The published ABEN also has a subword-level
linguistic attention branch; it is not reproduced: in crt_core every method shares one word-level vocabulary,
tokenised as the metrics tokenise.

State (batch-first): ``feats`` (B, L, D) the grid and ``cell_gain`` (B, L) = 1 + M_i (the modulated map is
``cell_gain · feats``, never built), ``feats_proj`` (B, L, A) = W_a a'_i + b, ``target_code`` (B, E),
``h0``/``c0`` (B, H), ``bow_logits`` (B, V), ``att_map`` (B, L) (reshape to (B, Hg, Wg) for figures).
Cache: ``{"h", "c", "attention"}``: (B, H), (B, H) and the decoder's α over the L modulated cells (B, L), always
present, as in SAT.
"""
from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from crt_core.config import ModelConfig
from crt_core.models.base import CaptionModel, FeatureBatch
from crt_core.models.lstm_attention import (AttentionLSTMCore, InitialState, check_grid, check_tokens, grid_linear,
                                           prefix_inputs)
from crt_core.tokens import SPECIALS

BOW_BIAS_INIT = -4.0


def box_coverage_map(boxes: Tensor, grid_h: int, grid_w: int) -> Tensor:
    """Fraction of each grid cell covered by a box.

    boxes (B, 4) normalised xyxy → (B, grid_h * grid_w) in [0, 1], row-major like ``grid.flatten(1, 2)``.
    """
    ys = torch.arange(grid_h + 1, dtype=boxes.dtype, device=boxes.device) / grid_h   # (Hg+1,) cell edges
    xs = torch.arange(grid_w + 1, dtype=boxes.dtype, device=boxes.device) / grid_w   # (Wg+1,)
    x0, y0, x1, y1 = (boxes[:, k:k + 1] for k in range(4))                            # (B, 1) each
    overlap_x = (torch.minimum(xs[1:], x1) - torch.maximum(xs[:-1], x0)).clamp(min=0) * grid_w  # (B, Wg)
    overlap_y = (torch.minimum(ys[1:], y1) - torch.maximum(ys[:-1], y0)).clamp(min=0) * grid_h  # (B, Hg)
    return (overlap_y.unsqueeze(2) * overlap_x.unsqueeze(1)).flatten(1)               # (B, Hg*Wg)


def bag_of_words(tokens: Tensor, vocab_size: int) -> Tensor:
    """tokens (B, T) → multi-hot (B, V) float of the words present, special tokens excluded."""
    bow = torch.zeros(tokens.shape[0], vocab_size, device=tokens.device)
    bow.scatter_(1, tokens, 1.0)
    bow[:, : len(SPECIALS)] = 0.0
    return bow


def attention_branch_loss(bow_logits: Tensor, bow_target: Tensor, weight: float = 1.0) -> Tensor:
    """Multi-label BCE of the branch's bag-of-words scores, summed over V, averaged over the batch."""
    bce = F.binary_cross_entropy_with_logits(bow_logits, bow_target.to(bow_logits.dtype), reduction="sum")
    return weight * bce / bow_logits.shape[0]


def modulate(feats: Tensor, att_map: Tensor) -> Tensor:
    """ABN's residual attention mechanism: a'_i = a_i ⊙ (1 + M_i); feats (B, L, D), att_map (B, L)."""
    return feats * (1.0 + att_map.unsqueeze(-1))


class AttentionBranch(nn.Module):
    """Steps 3-6 of the module docstring: grid + target code + box map → bag-of-words logits and M."""

    def __init__(self, feat_dim: int, code_dim: int, hidden_dim: int, vocab_size: int, box_map: bool = False) -> None:
        super().__init__()
        self.use_box_map = box_map
        self.hidden = nn.Linear(feat_dim + code_dim + int(box_map), hidden_dim)  # W_u: 1x1 conv over [a_i; t (; m_i)]
        self.word_maps = nn.Linear(hidden_dim, vocab_size)           # W_k: 1x1 conv to V channels
        self.to_attention = nn.Linear(vocab_size, 1)                  # w_M: 1x1 conv V → 1
        nn.init.constant_(self.word_maps.bias, BOW_BIAS_INIT)

    def forward(self, feats: Tensor, code: Tensor, box_map: Tensor | None) -> tuple[Tensor, Tensor]:
        """feats (B, L, D), code (B, E), box_map (B, L) or None → bow_logits (B, V), att_map (B, L).

        The fast path: both 1x1 convolutions after the ReLU are linear, so the (B, L, V) word maps are never
        built. GAP commutes with W_k: s = W_k mean_i(u_i) + b_k; and w_M^T (W_k u_i + b_k) + b_M =
        (W_k^T w_M)^T u_i + (w_M^T b_k + b_M). W_u [a_i; t; m_i] is split into W_a a_i + W_t t + w_m m_i, so the
        target code is not copied to every cell. Same parameters and, up to float rounding, the same values as
        :meth:`forward_reference` (``tests/test_sat_aben.py`` pins it); ~200x fewer multiply-adds for V = 1,200.
        """
        D, E = feats.shape[-1], code.shape[-1]
        w_u = self.hidden.weight                                       # (A, D + E (+ 1))
        pre = grid_linear(feats, w_u[:, :D]) + F.linear(code, w_u[:, D:D + E], self.hidden.bias).unsqueeze(1)
        if self.use_box_map:
            pre = pre + box_map.unsqueeze(-1) * w_u[:, D + E]           # (B, L, A)
        hidden = torch.relu(pre)                                       # (B, L, A) u_i
        bow_logits = self.word_maps(hidden.mean(dim=1))                # (B, V) = GAP_i(W_k u_i + b_k)
        w_m = self.to_attention.weight[0]                              # (V,)
        cell_weight = w_m @ self.word_maps.weight                      # (A,) W_k^T w_M
        cell_bias = w_m @ self.word_maps.bias + self.to_attention.bias  # (1,)
        att_map = torch.sigmoid(hidden @ cell_weight + cell_bias)      # (B, L)
        return bow_logits, att_map

    def forward_reference(self, feats: Tensor, code: Tensor, box_map: Tensor | None) -> tuple[Tensor, Tensor]:
        """The slow reference, as the module docstring writes steps 3-6: the (B, L, V) word maps built."""
        L = feats.shape[1]
        parts = [feats, code.unsqueeze(1).expand(-1, L, -1)]
        if self.use_box_map:
            parts.append(box_map.unsqueeze(-1))
        inputs = torch.cat(parts, dim=-1)
        hidden = torch.relu(self.hidden(inputs))                       # (B, L, A)
        word_maps = self.word_maps(hidden)                             # (B, L, V)
        bow_logits = word_maps.mean(dim=1)                             # (B, V) GAP
        att_map = torch.sigmoid(self.to_attention(word_maps)).squeeze(-1)  # (B, L)
        return bow_logits, att_map


class ABEN(CaptionModel):
    """Attention branch over the grid conditioned on the target, then a soft-attention LSTM decoder."""

    needs_grid = True

    def __init__(self, config: ModelConfig, deep_output: bool = True) -> None:
        super().__init__()
        if config.vocab_size <= len(SPECIALS):
            raise ValueError(f"ModelConfig.vocab_size must be set from the vocabulary (> {len(SPECIALS)}), got "
                             f"{config.vocab_size}")
        self.config = config
        code_dim = config.lstm.embed_dim
        self.box_inputs = bool(config.aben.box_inputs)
        self.target_code = nn.Linear(config.feat_dim + 4 * self.box_inputs, code_dim)
        self.branch = AttentionBranch(config.feat_dim, code_dim, config.lstm.att_dim, config.vocab_size,
                                      box_map=self.box_inputs)
        self.init_state = InitialState(config.feat_dim + code_dim, config.lstm.hidden_dim)
        lstm = config.lstm
        self.core = AttentionLSTMCore(config.vocab_size, lstm.embed_dim, config.feat_dim, lstm.hidden_dim,
                                      lstm.att_dim, config.dropout, extra_dim=code_dim, deep_output=deep_output)

    def _check_target(self, batch: FeatureBatch, batch_size: int) -> tuple[Tensor, Tensor]:
        D = self.config.feat_dim
        feat, box = batch.target_feat, batch.target_box
        if not self.box_inputs:
            box = torch.zeros(batch_size, 4) if feat is None else feat.new_zeros(batch_size, 4)  # not an input
        if feat is None or box is None:
            missing = [n for n, v in (("target_feat", feat), ("target_box", box)) if v is None]
            raise ValueError(f"ABEN: batch.{' and batch.'.join(missing)} missing; it needs the target crop "
                             f"feature (B, {D}) and box (B, 4)")
        if feat.shape != (batch_size, D):
            raise ValueError(f"ABEN: batch.target_feat must be ({batch_size}, {D}), got {tuple(feat.shape)}")
        if box.shape != (batch_size, 4):
            raise ValueError(f"ABEN: batch.target_box must be ({batch_size}, 4), got {tuple(box.shape)}")
        for name, value in (("target_feat", feat), ("target_box", box)):
            if not torch.isfinite(value).all():
                raise ValueError(f"ABEN: batch.{name} holds NaN or inf values")
        return feat, box

    def encode(self, batch: FeatureBatch, capture_attention: bool = False) -> dict[str, Any]:
        """Attention branch and initial state. ``att_map`` and the per-step α are there whatever capture_attention."""
        grid = batch.grid
        feats = check_grid(grid, self.config.feat_dim, "ABEN")                         # (B, L, D)
        target_feat, target_box = self._check_target(batch, feats.shape[0])
        code_in = torch.cat([target_feat, target_box], dim=-1) if self.box_inputs else target_feat
        code = torch.tanh(self.target_code(code_in))                                  # (B, E)
        box_map = (box_coverage_map(target_box, grid.shape[1], grid.shape[2]).to(feats.dtype)
                   if self.box_inputs else None)                                       # (B, L)
        bow_logits, att_map = self.branch(feats, code, box_map)                       # (B, V), (B, L)
        # a'_i = a_i (1 + M_i) (:func:`modulate`) is never built: the decoder applies the gain 1 + M_i to its
        # (B, L) weights (AttentionLSTMCore.step's cell_gain), and W_a a'_i + b = (1 + M_i) W_a a_i + b.
        gain = 1.0 + att_map                                                           # (B, L)
        mean_modulated = torch.bmm(gain.unsqueeze(1), feats).squeeze(1) / feats.shape[1]  # (B, D) mean_i a'_i
        h0, c0 = self.init_state(torch.cat([mean_modulated, code], dim=-1))           # (B, H) each
        feats_proj = gain.unsqueeze(-1) * grid_linear(feats, self.core.att_feat.weight) + self.core.att_feat.bias
        return {"feats": feats, "cell_gain": gain, "feats_proj": feats_proj, "target_code": code,
                "h0": h0, "c0": c0, "bow_logits": bow_logits, "att_map": att_map}

    def decode_step(self, prev_tokens: Tensor, step: int, state: dict[str, Any],
                    cache: Any | None) -> tuple[Tensor, Any]:
        """prev_tokens (B,) → logits (B, V); the cache carries (h, c). ``step`` is not needed by an LSTM."""
        h, c = (state["h0"], state["c0"]) if cache is None else (cache["h"], cache["c"])
        logits, h, c, alpha = self.core.step(prev_tokens, h, c, state["feats"], state["feats_proj"],
                                             extra=state["target_code"], cell_gain=state["cell_gain"])
        return logits, {"h": h, "c": c, "attention": alpha}

    def decode_prefix(self, state: dict[str, Any], tokens: Tensor) -> Tensor:
        """tokens (B, T) → logits (B, T, V) by the teacher-forced fast path (``AttentionLSTMCore.teacher_forced``,
        equal to ``decode_step`` at every position); stores the bag-of-words target in ``state["aux"]``."""
        check_tokens(tokens, self.config.vocab_size)
        logits, _ = self.core.teacher_forced(tokens, **prefix_inputs(state))
        state["aux"] = {"bow_target": bag_of_words(tokens, self.config.vocab_size)}
        return logits

    def aux_loss(self, state: dict[str, Any]) -> Tensor:
        """The attention-branch loss (module docstring) for the last ``decode_prefix`` on this state."""
        if "aux" not in state:
            raise RuntimeError("ABEN.aux_loss needs the tokens of a decode_prefix call on this state first")
        return attention_branch_loss(state["bow_logits"], state["aux"]["bow_target"], self.config.aben.att_loss)
