"""SAT: Show, Attend and Tell (Xu et al., ICML 2015), the paper's first baseline.

Input is the whole image's backbone grid ``batch.grid`` (B, Hg, Wg, D) only: no target box, no destination
(docs/design.md §5). The Hg·Wg grid cells are the annotation vectors a_i.

- h_0, c_0: two tanh MLPs over the mean annotation vector (Xu sec. 3.1.2).
- Soft attention with a tanh MLP, e_ti = w^T tanh(W_a a_i + W_h h_{t-1}) (Xu et al. eq. 4-5).
- The gating scalar β_t = σ(W_β h_{t-1}) multiplies the context vector (sec. 4.2.1).
- An LSTMCell over [E y_{t-1}; ẑ_t] (Xu et al. eq. 1-3).
- Deep output layer (Xu et al. eq. 7) by default; ``deep_output=False`` uses a linear layer on h_t instead.
- ``aux_loss`` is the doubly stochastic term λ mean_i (1 − Σ_t α_ti)^2 (Xu et al. eq. 14, scaled as the reference
  code) with λ = ModelConfig.sat.doubly_stochastic, averaged over the batch, Σ_t over real (non-PAD) input steps
  only. It is computed from the attention weights that the last ``decode_prefix`` on the same state stored under
  ``state["aux"]``; the base class's ``forward`` (encode → decode_prefix → aux_loss) therefore returns it.

State (batch-first): ``feats`` (B, L, D), ``feats_proj`` (B, L, A), ``h0``/``c0`` (B, H).
Cache: ``{"h", "c", "attention"}``, (B, H), (B, H) and (B, L); ``attention`` is the step's α over the grid
cells, always present (so ``decoding.greedy_decode(..., return_attention=True)`` works; reshape the result's
last dim to ``batch.grid.shape[1:3]`` for figures).
"""
from __future__ import annotations

from typing import Any

from torch import Tensor

from crt_core.config import ModelConfig
from crt_core.models.base import CaptionModel, FeatureBatch
from crt_core.models.lstm_attention import (AttentionLSTMCore, InitialState, check_grid, check_tokens,
                                            doubly_stochastic_penalty, masked_steps, prefix_inputs)


class SAT(CaptionModel):
    """Show, Attend and Tell over the grid features."""

    needs_grid = True

    def __init__(self, config: ModelConfig, deep_output: bool = True) -> None:
        super().__init__()
        if config.vocab_size <= 4:
            raise ValueError(f"ModelConfig.vocab_size must be set from the vocabulary (> 4), got "
                             f"{config.vocab_size}")
        self.config = config
        lstm = config.lstm
        self.init_state = InitialState(config.feat_dim, lstm.hidden_dim)
        self.core = AttentionLSTMCore(config.vocab_size, lstm.embed_dim, config.feat_dim, lstm.hidden_dim,
                                      lstm.att_dim, config.dropout, extra_dim=0, deep_output=deep_output)

    def encode(self, batch: FeatureBatch, capture_attention: bool = False) -> dict[str, Any]:
        """Grid → annotation vectors and h_0, c_0. α is always in the step cache, whatever capture_attention."""
        feats = check_grid(batch.grid, self.config.feat_dim, "SAT")   # (B, L, D)
        h0, c0 = self.init_state(feats.mean(dim=1))                    # (B, H) each
        return {"feats": feats, "feats_proj": self.core.project_features(feats), "h0": h0, "c0": c0}

    def decode_step(self, prev_tokens: Tensor, step: int, state: dict[str, Any],
                    cache: Any | None) -> tuple[Tensor, Any]:
        """prev_tokens (B,) → logits (B, V); the cache carries (h, c). ``step`` is not needed by an LSTM."""
        h, c = (state["h0"], state["c0"]) if cache is None else (cache["h"], cache["c"])
        logits, h, c, alpha = self.core.step(prev_tokens, h, c, state["feats"], state["feats_proj"])
        return logits, {"h": h, "c": c, "attention": alpha}

    def decode_prefix(self, state: dict[str, Any], tokens: Tensor) -> Tensor:
        """tokens (B, T) → logits (B, T, V) by the teacher-forced fast path (``AttentionLSTMCore.teacher_forced``,
        equal to ``decode_step`` at every position); also stores α (B, T, L) and the step mask in ``state["aux"]``."""
        check_tokens(tokens, self.config.vocab_size)
        logits, alphas = self.core.teacher_forced(tokens, **prefix_inputs(state))
        state["aux"] = {"alphas": alphas, "step_mask": masked_steps(tokens)}
        return logits

    def aux_loss(self, state: dict[str, Any]) -> Tensor:
        """λ mean_i (1 − Σ_t α_ti)^2 (Xu eq. 14, mean over cells) over the last ``decode_prefix`` on this state."""
        if "aux" not in state:
            raise RuntimeError("SAT.aux_loss needs the attention of a decode_prefix call on this state first")
        aux = state["aux"]
        return doubly_stochastic_penalty(aux["alphas"], aux["step_mask"], self.config.sat.doubly_stochastic)
