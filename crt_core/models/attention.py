"""Box multi-head attention (paper eqs. 3-9, after ORT) and a plain multi-head attention with a KV cache.

Box attention, per head:

- projections        Q_E, K_E, V_E = W_qe h, W_ke h, W_ve h   eq. (4)    (:meth:`BoxMultiHeadAttention.project`)
- visual logits      ω_A = Q Kᵀ / √d_k                        eq. (5)    (:func:`visual_logits`)
- geometric weight   ω_G = ReLU(f_em(Λ) W_G), one W_G per head eq. (3)  (:func:`geometric_weights`)
- combined weight    ω = ω_G·exp(ω_A) / Σ_l ω_G·exp(ω_A)
                       = softmax(ω_A + log(max(ω_G, 1e-6)))  eq. (6)    (:func:`box_attention_weights`)
- one head           h_sa = ω V_E                             eq. (7)    (:func:`head_output`)
- multi-head         h_mh = [h_sa^1 … h_sa^N_E] W^M           eq. (8)    (:func:`merge_heads` + ``out``)
- encoder layer      h_out = f_FFN(h_mh)                      eq. (9)    (:class:`FeedForward`)

:func:`box_attention_weights_product` is the slow product form, kept only as the reference the log-space form
is tested against. The modules never materialise ω unless asked to capture it: the fast path hands
log(max(ω_G, 1e-6)) plus the padding mask to ``F.scaled_dot_product_attention`` as its additive mask, which
computes exactly softmax(ω_A + mask) V.

Masks are boolean ``key_mask`` (B, S), True where a key is a real region. Padded keys get exactly 0 weight; a
query row with no valid key at all gets all-zero weights (and a zero output), never NaN, also in backward.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from crt_core.models import kv_cache
from crt_core.models.dropout import Dropout, dropout

GEO_FLOOR = 1e-6   # ω_G is clamped at this before the log, as in ORT's released code


def visual_logits(q: Tensor, k: Tensor) -> Tensor:
    """Eq. (5), the visual part of box MHA: ω_A = Q Kᵀ / √d_k. q (B, H, N, dk), k (B, H, S, dk) → (B, H, N, S)."""
    return q @ k.transpose(-2, -1) / math.sqrt(q.shape[-1])


def geometric_weights(geo_emb: Tensor, w_g: nn.Linear) -> Tensor:
    """Eq. (3), the geometric part of box MHA: ω_G = ReLU(f_em(Λ) W_G).

    geo_emb (B, N, S, G) → (B, H, N, S). ``w_g`` is ``Linear(G, H)``: its h-th output column is head h's own
    W_G (with bias, as in ORT's code), i.e. one W_G per head.
    """
    return F.relu(w_g(geo_emb)).permute(0, 3, 1, 2)


def _mask_value(dtype: torch.dtype) -> float:
    return torch.finfo(dtype).min


def padding_bias(key_mask: Tensor, dtype: torch.dtype) -> Tensor:
    """key_mask (B, S) bool → additive bias (B, 1, 1, S): 0 for real keys, the dtype's most negative value else.

    A finite value (not -inf) keeps rows without any valid key finite through softmax and its backward; those
    rows are zeroed afterwards by :func:`query_has_keys`.
    """
    bias = torch.zeros(key_mask.shape, dtype=dtype, device=key_mask.device)
    return bias.masked_fill(~key_mask, _mask_value(dtype))[:, None, None, :]


def query_has_keys(key_mask: Tensor) -> Tensor:
    """(B, S) bool → (B, 1, 1, 1) float, 1 where the sample has at least one valid key."""
    return key_mask.any(dim=-1).to(torch.get_default_dtype())[:, None, None, None]


def log_geometric_bias(omega_g: Tensor, key_mask: Tensor | None) -> Tensor:
    """log(max(ω_G, 1e-6)) (B, H, N, S), with padded keys set to the dtype's most negative value."""
    bias = torch.log(omega_g.clamp(min=GEO_FLOOR))
    if key_mask is not None:
        bias = bias.masked_fill(~key_mask[:, None, None, :], _mask_value(bias.dtype))
    return bias


def box_attention_weights(omega_a: Tensor, omega_g: Tensor, key_mask: Tensor | None = None) -> Tensor:
    """Eq. (6), the combined weight of box MHA in log space: ω = softmax(ω_A + log(max(ω_G, 1e-6))), masked.

    omega_a, omega_g (B, H, N, S); key_mask (B, S) bool → ω (B, H, N, S); padded keys get exactly 0, rows with no
    valid key are all 0.
    """
    w = torch.softmax(omega_a + log_geometric_bias(omega_g, key_mask), dim=-1)
    if key_mask is not None:
        w = w * query_has_keys(key_mask).to(w.dtype)
    return w


def box_attention_weights_product(omega_a: Tensor, omega_g: Tensor, key_mask: Tensor | None = None) -> Tensor:
    """Eq. (6) in the paper's product form, ω = ω_G·exp(ω_A) / Σ_l ω_G·exp(ω_A).

    The slow reference for tests only: it overflows for large logits and is undefined when every ω_G of a row is
    0 (the log-space form floors ω_G at 1e-6; this one floors it identically so the two agree).
    """
    num = omega_g.clamp(min=GEO_FLOOR) * torch.exp(omega_a)
    if key_mask is not None:
        num = num * key_mask[:, None, None, :].to(num.dtype)
    den = num.sum(dim=-1, keepdim=True)
    return torch.where(den > 0, num / den.clamp(min=torch.finfo(num.dtype).tiny), torch.zeros_like(num))


def head_output(weights: Tensor, v: Tensor) -> Tensor:
    """Eq. (7), one head: h_sa = ω V_E. weights (B, H, N, S), v (B, H, S, dk) → (B, H, N, dk)."""
    return weights @ v


def split_heads(x: Tensor, n_heads: int) -> Tensor:
    """(B, N, H*dk) → (B, H, N, dk)."""
    b, n, d = x.shape
    return x.view(b, n, n_heads, d // n_heads).transpose(1, 2)


def merge_heads(x: Tensor) -> Tensor:
    """(B, H, N, dk) → (B, N, H*dk): the concatenation [h_sa^1 … h_sa^N_E] of eq. (8), before W^M."""
    b, h, n, dk = x.shape
    return x.transpose(1, 2).reshape(b, n, h * dk)


@dataclass
class AttentionCapture:
    """What an attention call captured: the combined weights ω and (box attention only) ω_G."""

    weights: Tensor                 # (B, H, N, S)
    geo: Tensor | None = None       # (B, H, N, S)


class BoxMultiHeadAttention(nn.Module):
    """Box multi-head self-attention over regions (eqs. 3-8): visual logits (5) biased by geometric weights (3)."""

    def __init__(self, d_model: int, n_heads: int, geo_dim: int = 64, dropout: float = 0.1) -> None:
        super().__init__()
        if d_model % n_heads != 0:
            raise ValueError(f"d_model {d_model} must be divisible by n_heads {n_heads}")
        self.n_heads = n_heads
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.out = nn.Linear(d_model, d_model)
        self.w_g = nn.Linear(geo_dim, n_heads)   # one W_G (geo_dim → 1) per head
        self.dropout = dropout

    def project(self, h: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Eq. (4): Q_E, K_E, V_E = W_qe h, W_ke h, W_ve h. h (B, N, d) → three (B, H, N, dk)."""
        q, k, v = self.qkv(h).chunk(3, dim=-1)
        return split_heads(q, self.n_heads), split_heads(k, self.n_heads), split_heads(v, self.n_heads)

    def forward(self, x: Tensor, geo_emb: Tensor, key_mask: Tensor,
                capture: bool = False) -> tuple[Tensor, AttentionCapture | None]:
        """x (B, N, d), geo_emb (B, N, N, G), key_mask (B, N) bool → (B, N, d), capture or None.

        Eqs. (4)-(8) in order: projections, ω_G (3) and ω_A (5) combined into ω (6), one head per ω (7), the
        heads concatenated and projected by W^M (8) in ``self.out``.
        """
        q, k, v = self.project(x)                                                         # each (B, H, N, dk)
        omega_g = geometric_weights(geo_emb, self.w_g)                                    # (B, H, N, N)
        p_drop = self.dropout if self.training else 0.0
        if capture:
            w = box_attention_weights(visual_logits(q, k), omega_g, key_mask)            # (B, H, N, N)
            y = head_output(dropout(w, p_drop, self.training), v)
            cap = AttentionCapture(weights=w.detach(), geo=omega_g.detach())
        else:
            bias = log_geometric_bias(omega_g, key_mask)
            y = F.scaled_dot_product_attention(q, k, v, attn_mask=bias, dropout_p=p_drop)
            y = y * query_has_keys(key_mask).to(y.dtype)
            cap = None
        return self.out(merge_heads(y)), cap


class FeedForward(nn.Module):
    """Eq. (9), f_FFN: position-wise Linear → ReLU → dropout → Linear."""

    def __init__(self, d_model: int, d_ff: int, dropout: float = 0.1) -> None:
        super().__init__()
        self.fc1 = nn.Linear(d_model, d_ff)
        self.fc2 = nn.Linear(d_ff, d_model)
        self.dropout = Dropout(dropout)

    def forward(self, x: Tensor) -> Tensor:
        """x (..., d) → (..., d); the ReLU runs in place on fc1's output (no extra buffer; same values and
        gradients as out of place)."""
        return self.fc2(self.dropout(torch.relu_(self.fc1(x))))


class BoxEncoderLayer(nn.Module):
    """One encoder layer: box MHA and an FFN, each as a residual branch with LayerNorm.

    Pre-norm (x + Dropout(f(LayerNorm(x)))), as in ORT's released code (which builds on the Annotated
    Transformer); the encoder stack adds a final LayerNorm.
    """

    def __init__(self, d_model: int, n_heads: int, d_ff: int, geo_dim: int = 64, dropout: float = 0.1) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(d_model)
        self.attn = BoxMultiHeadAttention(d_model, n_heads, geo_dim, dropout)
        self.norm2 = nn.LayerNorm(d_model)
        self.ffn = FeedForward(d_model, d_ff, dropout)
        self.dropout = Dropout(dropout)

    def forward(self, x: Tensor, geo_emb: Tensor, key_mask: Tensor,
                capture: bool = False) -> tuple[Tensor, AttentionCapture | None]:
        a, cap = self.attn(self.norm1(x), geo_emb, key_mask, capture)
        x = x + self.dropout(a)
        x = x + self.dropout(self.ffn(self.norm2(x)))
        return x, cap


def prefix_attention(q: Tensor, k: Tensor, v: Tensor, key_mask: Tensor | None, causal: bool, capture: bool,
                     p_drop: float, training: bool) -> tuple[Tensor, Tensor | None]:
    """softmax(Q Kᵀ/√dk + mask) V for whole sequences (the decoder's attention, eqs. (10)-(11)): q (B, H, N, dk),
    k/v (B, H, S, dk), key_mask (B, S) bool → (B, H, N, dk), weights (B, H, N, S) (None unless ``capture``).

    ``causal`` masks key s > query n (used with N == S, the full-prefix path); a row without any valid key gets a
    zero output.
    """
    n, s = q.shape[2], k.shape[2]
    bias = None
    if key_mask is not None:
        bias = padding_bias(key_mask, q.dtype)                          # (B, 1, 1, S)
    elif causal:
        future = torch.ones(n, s, dtype=torch.bool, device=q.device).triu(1 + s - n)
        bias = torch.zeros(n, s, dtype=q.dtype, device=q.device).masked_fill(future, _mask_value(q.dtype))
    weights = None
    if capture:
        logits = visual_logits(q, k) if bias is None else visual_logits(q, k) + bias
        w = torch.softmax(logits, dim=-1)                               # (B, H, N, S)
        if key_mask is not None:
            w = w * query_has_keys(key_mask).to(w.dtype)
        y = dropout(w, p_drop, training) @ v
        weights = w.detach()
    elif causal and n == s:
        y = F.scaled_dot_product_attention(q, k, v, is_causal=True, dropout_p=p_drop)
    else:
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=bias, dropout_p=p_drop)
    if key_mask is not None:
        y = y * query_has_keys(key_mask).to(y.dtype)
    return y, weights


class MultiHeadAttention(nn.Module):
    """Plain multi-head attention whose keys/values are projected separately, so a decoder can cache them.

    ``project_kv(src)`` gives (k, v), each (B, H, S, dk); ``forward(x, k, v, ...)`` attends from x (B, N, d). The
    incremental decoder attends from one new position per row through :meth:`self_attention_step` (its keys and
    values written in place into the preallocated buffers of :mod:`.kv_cache`, never concatenated) and
    :meth:`cross_attention_step`. Every path is :meth:`_attend`: W_Q x, an attention over the heads, then W^O
    over the concatenated heads, so the projections exist once.
    """

    def __init__(self, d_model: int, n_heads: int, dropout: float = 0.1) -> None:
        super().__init__()
        if d_model % n_heads != 0:
            raise ValueError(f"d_model {d_model} must be divisible by n_heads {n_heads}")
        self.n_heads = n_heads
        self.q = nn.Linear(d_model, d_model)
        self.kv = nn.Linear(d_model, 2 * d_model)
        self.out = nn.Linear(d_model, d_model)
        self.dropout = dropout

    def _p_drop(self) -> float:
        return self.dropout if self.training else 0.0

    def _attend(self, x: Tensor, attend: Callable[[Tensor], tuple[Tensor, Tensor | None]]
                ) -> tuple[Tensor, Tensor | None]:
        """x (..., d) → W^O [head_1 … head_H] (..., d) and the weights ``attend`` returned.

        ``attend`` maps the queries W_Q x (..., d) to the concatenated heads (..., d); it splits the heads in the
        layout its attention reads (each path's own reshapes, so neither pays for a generic one).
        """
        y, weights = attend(self.q(x))
        return self.out(y), weights

    def project_kv(self, src: Tensor) -> tuple[Tensor, Tensor]:
        """src (B, S, d) → k, v, each (B, H, S, dk)."""
        k, v = self.kv(src).chunk(2, dim=-1)
        return split_heads(k, self.n_heads), split_heads(v, self.n_heads)

    def forward(self, x: Tensor, k: Tensor, v: Tensor, key_mask: Tensor | None = None, causal: bool = False,
                capture: bool = False) -> tuple[Tensor, Tensor | None]:
        """x (B, N, d), k/v (B, H, S, dk), key_mask (B, S) bool → (B, N, d), weights (B, H, N, S) or None.

        ``causal`` masks key s > query n (used with N == S, the full-prefix path).
        """
        if causal and key_mask is not None:
            raise ValueError("causal attention takes no key_mask (decoder prefixes are never padded on the left)")

        def attend(q: Tensor) -> tuple[Tensor, Tensor | None]:                 # q (B, N, d)
            y, weights = prefix_attention(split_heads(q, self.n_heads), k, v, key_mask, causal, capture,
                                          self._p_drop(), self.training)       # (B, H, N, dk)
            return merge_heads(y), weights

        return self._attend(x, attend)

    def self_attention_step(self, x: Tensor, cache: dict[str, Any], layer: int) -> Tensor:
        """Causal self-attention of one new position per row: x (rows, d) → (rows, d).

        Its keys/values are written at ``cache["length"]`` of ``layer``'s preallocated buffer; it then attends
        over all the positions so far (:func:`.kv_cache.self_attention_step`).
        """
        rows, d = x.shape
        h = self.n_heads
        kv = self.kv(x).view(rows, 2, h, d // h)                                # (rows, 2, H, dk)
        keys, values = kv_cache.write_position(cache, layer, kv)               # (t+1, rows, H, dk) each

        def attend(q: Tensor) -> tuple[Tensor, None]:                           # q (rows, d)
            y = kv_cache.self_attention_step(q.view(rows, h, d // h), keys, values, self._p_drop(), self.training)
            return y.reshape(rows, d), None                                     # y (rows, H, dk)

        return self._attend(x, attend)[0]

    def cross_attention_step(self, x: Tensor, keys_t: Tensor, values: Tensor, bias: Tensor | None,
                             has_keys: Tensor | None, need_weights: bool = True) -> tuple[Tensor, Tensor | None]:
        """Attention of one new position per row over the encoder output: x (rows, d), keys_t (B, H, dk, R),
        values (B, H, R, dk) shared by the rows // B rows of a sample → (rows, d), weights (rows, H, R) or None
        (:func:`.kv_cache.grouped_cross_attention`)."""
        rows, d = x.shape
        h = self.n_heads

        def attend(q: Tensor) -> tuple[Tensor, Tensor | None]:                 # q (rows, d)
            y, weights = kv_cache.grouped_cross_attention(q.view(rows, h, d // h), keys_t, values, bias, has_keys,
                                                          self._p_drop(), self.training, need_weights)
            return y.reshape(rows, d), weights                                  # y (rows, H, dk)

        return self._attend(x, attend)
