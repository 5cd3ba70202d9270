"""The Case Relation Transformer (CRT) of Kambara & Sugiura (2021), and ORT, which is CRT over the context regions
only. Read top to bottom, this module is the paper's model in one pass:

- the input x = (x_targ, x_dest, X_cont), x_i = (x_V, x_G), eqs. (1)-(2): :class:`~crt_core.models.base.FeatureBatch`;
- the CRB, h_V = {f_FC(x_V^targ), f_FC(x_V^dest), f_FC(x_V^cont)} (unnumbered): :class:`CaseRelationBlock`;
- the displacement Λ of the region boxes and f_em(Λ) (unnumbered, Λ): :meth:`BoxEncoder.geometry`;
- N_E box multi-head attention layers, eqs. (3)-(9): :class:`BoxEncoder` (its layers: :mod:`crt_core.models.attention`);
- the decoder, masked self-attention over y_1:k and cross-attention, eqs. (10)-(11): :class:`DecoderLayer`;
- the generator p(ŷ) = softmax(f_FC(h_g)), eq. (12): :meth:`CRTModel.generate` (the loss, eq. (13), is training's).

- **CRB**: one ``Linear → ReLU → Dropout`` projection per role (target, destination, context; the ReLU and
  dropout follow ORT's ``att_embed``) plus a learned role embedding, over regions already ordered
  [targ, dest, cont...]. Without the per-role projection or the role embedding the target would be
  indistinguishable from its copy among the context regions. Regions of roles not in ``config.streams`` are
  masked out entirely (ablations a-g): they are never a key of any attention, and the add-ons read them as
  padding (:meth:`CaseRelationBlock.seen_roles`), so they cannot change the output.
- **Encoder**: box multi-head attention (eqs. 3-9) with the pairwise displacement Λ of the region boxes,
  pre-norm layers as in ORT's code, and a final LayerNorm. There is no positional encoding: the encoder is
  permutation-equivariant over regions, and only the role embedding tells the target from the context.
- **Decoder**: pre-norm layers of masked self-attention, cross-attention over the encoder output and an FFN,
  token embedding ×√d plus sinusoidal positions; a per-layer KV cache for incremental decoding.
- **Generator**: p(ŷ) = softmax(FC(h)); the model returns the logits FC(h), the loss applies the softmax.

ORT (Herdade et al. 2019) as its released code has it: the same encoder-decoder over the context regions only,
with :class:`SharedRegionEmbedding` (ORT's ``att_embed``: one ``Linear → ReLU → Dropout`` for every region, no
role embedding) instead of the CRB, and (set by the run's recipe, ``training.run_config.run_model_config``) ORT's
displacement variant. Ablation (a) stays CRT with only the context stream: CRB projection + role embedding.

This repository's add-ons (signed geometry, position, relations, source bin, spatial plan; all off by default) are
not in this module: :mod:`crt_core.models.crt_addons` lists them. The CRB meets them in one loop
(:class:`~crt_core.models.crb_hook.CRBAddon`), ``encode`` in one call (``crt_addons.encoded_state``), the decoder
where BOS carries the spatial plan; each such line is marked "add-ons".
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor, nn

from crt_core.config import STREAMS, ModelConfig
from crt_core.errors import UserError
from crt_core.geometry import displacement, sinusoidal_embedding
from crt_core.models import kv_cache
from crt_core.models.dropout import Dropout
from crt_core.models.attention import (AttentionCapture, BoxEncoderLayer, FeedForward, MultiHeadAttention, padding_bias,
                                       query_has_keys)
from crt_core.models.base import ROLE_OF_STREAM, ROLE_PAD, CaptionModel, FeatureBatch
from crt_core.models.crb_hook import CRBInputs
from crt_core.models.crt_addons import ADDON_LOSSES, attach_crb_addons, check_addons, encoded_state, spatial_plan_for
from crt_core.models.spatial_plan import plan_rows, with_plan
from crt_core.tokens import PAD_ID


def _check_config(config: ModelConfig) -> None:
    """The config's model options that do not go together (UserError naming the field): a config (a profile with
    ``--set``, or a run's config.json) sets them."""
    if config.vocab_size <= 4:
        raise UserError(f"model.vocab_size must be set from the vocabulary (> 4), got {config.vocab_size}")
    unknown = [s for s in config.streams if s not in STREAMS]
    if unknown or not config.streams:
        raise UserError(f"model.streams must be a non-empty subset of {STREAMS}, got {config.streams}")
    if config.d_model % config.n_heads != 0:
        raise UserError(f"model.d_model {config.d_model} must be divisible by model.n_heads {config.n_heads}")
    check_addons(config)                                                        # add-ons


# ---- Case Relation Block -------------------------------------------------------------------------------------
class CaseRelationBlock(nn.Module):
    """(unnumbered, CRB): per-role projection plus role embedding, h_V = {f_FC(x_V^targ), f_FC(x_V^dest),
    f_FC(x_V^cont)} in this order; (B, R, D) features → h_V (B, R, d) and the valid mask. The add-ons on
    (:func:`~crt_core.models.crt_addons.attach_crb_addons`) then add their terms to h_V, in one loop."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.streams = tuple(s for s in STREAMS if s in config.streams)
        self.proj = nn.ModuleDict({s: nn.Sequential(nn.Linear(config.feat_dim, config.d_model), nn.ReLU(),
                                                    Dropout(config.dropout)) for s in self.streams})
        self.role_embedding = nn.Embedding(len(ROLE_OF_STREAM) + 1, config.d_model, padding_idx=ROLE_PAD)
        self.active_roles = tuple(ROLE_OF_STREAM[s] for s in self.streams)
        self.addons = attach_crb_addons(self, config)                           # add-ons: () in the paper's CRT

    def seen_roles(self, roles: Tensor) -> Tensor:
        """roles (B, R) long with every region of a stream not in ``config.streams`` (ablations a-f) given as
        padding (ROLE_PAD): the roles the add-ons read (:class:`~crt_core.models.crb_hook.CRBInputs`, the plan's
        look-alike score, the same-kind objective), so a masked stream reaches the output by no path, theirs
        included. Under (g) only padding is ROLE_PAD, as before."""
        seen = torch.zeros_like(roles, dtype=torch.bool)
        for role in self.active_roles:
            seen = seen | (roles == role)
        return roles.masked_fill(~seen, ROLE_PAD)

    def forward(self, feats: Tensor, roles: Tensor, boxes: Tensor | None = None,
                source_bin: tuple[Tensor | None, Tensor | None] = (None, None)) -> tuple[Tensor, Tensor]:
        """feats (B, R, D), roles (B, R) long, boxes (B, R, 4) normalised xyxy (read by the add-ons only),
        source_bin (feat (B, D), box (B, 4)) of the bin holding the target (read by ``model.crt.source_bin`` only)
        → h (B, R, d), valid (B, R) bool (active, non-padding roles)."""
        b, r, _ = feats.shape
        d = self.role_embedding.embedding_dim
        h = feats.new_zeros(b, r, d)
        valid = torch.zeros(b, r, dtype=torch.bool, device=feats.device)
        for stream in self.streams:
            is_role = roles == ROLE_OF_STREAM[stream]                           # (B, R)
            proj = self.proj[stream](feats[is_role])                           # (n_role, d)
            # under autocast the projection is bf16 while the buffer is fp32; masked_scatter needs one dtype
            h = h.to(proj.dtype).masked_scatter(is_role[..., None], proj)
            valid = valid | is_role
        h = h + self.role_embedding(roles.masked_fill(~valid, ROLE_PAD))       # (B, R, d)
        inputs = CRBInputs(feats, self.seen_roles(roles), boxes, valid, source_bin)   # add-ons: seen streams only
        for addon in self.addons:                                               # add-ons
            h = addon.add(self, h, inputs)                                      # (B, R, d)
        return h, valid


class SharedRegionEmbedding(nn.Module):
    """ORT's input embedding: one ``Linear → ReLU → Dropout`` shared by all regions, no role embedding; only the
    regions of the context stream (ORT's detections) are valid. feats (B, R, D) → h (B, R, d), valid (B, R)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.proj = nn.Sequential(nn.Linear(config.feat_dim, config.d_model), nn.ReLU(), Dropout(config.dropout))

    def forward(self, feats: Tensor, roles: Tensor, boxes: Tensor | None = None,
                source_bin: tuple[Tensor | None, Tensor | None] = (None, None)) -> tuple[Tensor, Tensor]:
        valid = roles == ROLE_OF_STREAM["context"]                              # (B, R)
        h = self.proj(feats) * valid[..., None].to(feats.dtype)                # (B, R, d), padding rows 0
        return h, valid

    def seen_roles(self, roles: Tensor) -> Tensor:
        """roles (B, R) long with every region but the context's given as padding (ROLE_PAD): what ORT sees, as
        :meth:`CaseRelationBlock.seen_roles` says it for CRT."""
        return roles.masked_fill(roles != ROLE_OF_STREAM["context"], ROLE_PAD)


# ---- encoder, eqs. (3)-(9) -----------------------------------------------------------------------------------
def drop_empty_slots(h: Tensor, boxes: Tensor, valid: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Remove the region slots that no sample of the batch uses (another stream's slots in an ablation, context
    padding beyond the batch's largest scene), keeping the CRB order. Exact: a masked key adds exp(−inf) = 0
    to every softmax and a padded query row is never read, so only float rounding can change; the encoder
    then costs O(R'²) instead of O(R²) (ablation (c) attends over 1 slot instead of N + 2 = 32).

    h (B, R, d), boxes (B, R, 4), valid (B, R) bool → the same with R' = the used slots (at least 1).
    """
    keep = valid.any(dim=0)                                                    # (R,)
    if bool(keep.all()):
        return h, boxes, valid
    if not bool(keep.any()):
        keep[0] = True                 # no sample has a valid region: keep one (masked) slot, as before
    return h[:, keep], boxes[:, keep], valid[:, keep]


class BoxEncoder(nn.Module):
    """N box-attention layers and a final LayerNorm; Λ and Emb(Λ) are computed once and shared by all layers."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.layers = nn.ModuleList(BoxEncoderLayer(config.d_model, config.n_heads, config.d_ff, config.geo_dim,
                                                    config.dropout) for _ in range(config.n_enc_layers))
        self.norm = nn.LayerNorm(config.d_model)

    def geometry(self, boxes: Tensor) -> Tensor:
        """boxes (B, R, 4) → f_em(Λ) (B, R, R, G) (unnumbered Λ, then f_em of eq. 3); ``model.displacement_variant``
        picks the paper's Λ, ORT's, or the signed one (an add-on), all in :func:`crt_core.geometry.displacement`."""
        c = self.config
        return sinusoidal_embedding(displacement(boxes, c.displacement_variant), c.geo_dim, c.geo_wave_len,
                                    c.geo_scale)

    def forward(self, x: Tensor, boxes: Tensor, key_mask: Tensor,
                capture: bool = False) -> tuple[Tensor, list[AttentionCapture]]:
        """Eqs. (3)-(9), N_E times: h_V (B, R, d), boxes (B, R, 4), key_mask (B, R) → (B, R, d), the captures."""
        geo = self.geometry(boxes).to(x.dtype)                                     # (B, R, R, G)
        captures: list[AttentionCapture] = []
        for layer in self.layers:
            x, cap = layer(x, geo, key_mask, capture)                              # (B, R, d)
            if cap is not None:
                captures.append(cap)
        return self.norm(x), captures


# ---- decoder, eqs. (10)-(11) ---------------------------------------------------------------------------------
def sinusoidal_positions(positions: Tensor, d_model: int) -> Tensor:
    """Vaswani et al.'s fixed positional encoding: positions (T,) long → (T, d_model)."""
    half = torch.arange(0, d_model, 2, device=positions.device, dtype=torch.float32)
    inv_freq = torch.exp(-math.log(10000.0) * half / d_model)                 # (d/2,)
    angles = positions.to(torch.float32)[:, None] * inv_freq[None, :]         # (T, d/2)
    pe = torch.zeros(positions.shape[0], d_model, device=positions.device)
    pe[:, 0::2] = torch.sin(angles)
    pe[:, 1::2] = torch.cos(angles[:, : d_model // 2])
    return pe


class DecoderLayer(nn.Module):
    """Eqs. (10)-(11): a pre-norm Transformer decoder layer over y_1:k (10): masked self-attention, the
    cross-attention Q_D, K_D, V_D over the encoder output (11), and an FFN."""

    def __init__(self, d_model: int, n_heads: int, d_ff: int, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(d_model)
        self.self_attn = MultiHeadAttention(d_model, n_heads, dropout)
        self.norm2 = nn.LayerNorm(d_model)
        self.cross_attn = MultiHeadAttention(d_model, n_heads, dropout)
        self.norm3 = nn.LayerNorm(d_model)
        self.ffn = FeedForward(d_model, d_ff, dropout)
        self.dropout = Dropout(dropout)

    def _sublayers(self, x: Tensor, self_attend: Callable[[Tensor], Tensor],
                   cross_attend: Callable[[Tensor], tuple[Tensor, Tensor | None]]) -> tuple[Tensor, Tensor | None]:
        """The layer's residual structure, the same for the whole prefix and for one cached step: x (..., d) →
        (..., d) and the cross-attention weights ``cross_attend`` returned.

        Pre-norm residual branches x + Dropout(f(LayerNorm(x))) for f = masked self-attention over y_1:k (10),
        the cross-attention Q_D, K_D, V_D over the encoder output (11), then the FFN.
        """
        x = x + self.dropout(self_attend(self.norm1(x)))
        c, weights = cross_attend(self.norm2(x))
        x = x + self.dropout(c)
        x = x + self.dropout(self.ffn(self.norm3(x)))
        return x, weights

    def forward(self, x: Tensor, cross_kv: tuple[Tensor, Tensor], memory_mask: Tensor, capture: bool = False
                ) -> tuple[Tensor, tuple[Tensor, Tensor], Tensor | None]:
        """The whole prefix x (B, T, d), attending causally → (B, T, d), its self-attention (k, v), cross weights
        (B, H, T, R) or None. Incremental decoding uses :meth:`step`."""
        self_kv: list[tuple[Tensor, Tensor]] = []

        def self_attend(hx: Tensor) -> Tensor:                                    # hx (B, T, d)
            k, v = self.self_attn.project_kv(hx)                                 # (B, H, T, dk)
            self_kv.append((k, v))
            return self.self_attn(hx, k, v, causal=True)[0]

        x, weights = self._sublayers(x, self_attend, lambda hx: self.cross_attn(
            hx, cross_kv[0], cross_kv[1], key_mask=memory_mask, capture=capture))
        return x, self_kv[0], weights

    def step(self, x: Tensor, layer: int, cache: dict[str, Any], cross_keys_t: Tensor, cross_values: Tensor,
             cross_bias: Tensor | None, has_keys: Tensor | None, need_weights: bool = True
             ) -> tuple[Tensor, Tensor | None]:
        """One new position: x (rows, d) → (rows, d), cross weights (rows, H, R) (None unless ``need_weights``).

        :meth:`forward`'s residual structure on that position, through the preallocated cache (``kv_cache``):
        its k, v are written at ``cache["length"]``; the cross keys (B, H, dk, R) may be shared by rows // B rows
        per sample; ``cross_bias`` / ``has_keys`` None: no padding / every sample has a key.
        """
        return self._sublayers(
            x, lambda hx: self.self_attn.self_attention_step(hx, cache, layer),
            lambda hx: self.cross_attn.cross_attention_step(hx, cross_keys_t, cross_values, cross_bias, has_keys,
                                                            need_weights))


class CRTModel(CaptionModel):
    """CRT (and ORT with ``streams=("context",)``) behind the :class:`CaptionModel` interface.

    ``encode`` returns the state ``{"memory", "memory_mask", "cross_kv", "cross_keys_t", "memory_bias",
    "memory_has_keys", "capture_attention", "rows_per_sample"}`` (``expand_state`` raises ``rows_per_sample``
    instead of repeating), what the add-ons add (``crt_addons.encoded_state``), and ``"encoder_attention"``: per
    layer {"weights": ω, "geo": ω_G}, each (B, H, R, R), when capturing. The decoder cache is
    ``kv_cache.new_cache``'s preallocated, time-major buffers (``"kv"``, per layer (capacity, 2, rows, H, dk),
    ``"length"`` positions filled) plus the position table; when the state was encoded with
    ``capture_attention=True``, each step also puts its cross-attention, (B, L, H, R), in ``cache["attention"]``.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        _check_config(config)
        self.config = config
        self.crb: nn.Module = SharedRegionEmbedding(config) if config.method == "ort" else CaseRelationBlock(config)
        self.encoder = BoxEncoder(config)
        self.token_embedding = nn.Embedding(config.vocab_size, config.d_model, padding_idx=PAD_ID)
        self.embed_dropout = Dropout(config.dropout)
        self.decoder = nn.ModuleList(DecoderLayer(config.d_model, config.n_heads, config.d_ff, config.dropout)
                                     for _ in range(config.n_dec_layers))
        self.decoder_norm = nn.LayerNorm(config.d_model)
        self.generator = nn.Linear(config.d_model, config.vocab_size)
        self.needs_source_bin = bool(config.crt.source_bin)                     # add-ons
        self.plan = spatial_plan_for(config)                                    # add-ons: None in the paper's CRT
        self._init_weights()

    def _init_weights(self) -> None:
        """Xavier-uniform for every matrix, as in ORT's code (the Annotated Transformer's init)."""
        for name, p in self.named_parameters():
            if p.dim() > 1 and "embedding" not in name:
                nn.init.xavier_uniform_(p)
        nn.init.normal_(self.token_embedding.weight, std=self.config.d_model ** -0.5)
        with torch.no_grad():
            self.token_embedding.weight[PAD_ID].zero_()

    # ---- encoder -------------------------------------------------------------------------------------------
    def encode(self, batch: FeatureBatch, capture_attention: bool = False) -> dict[str, Any]:
        """Eqs. (1)-(9): the regions of ``batch`` → CRB → box-attention encoder → the decoder's state."""
        feats, boxes, roles = batch.region_feats, batch.region_boxes, batch.region_roles
        if feats.dim() != 3 or boxes.shape != feats.shape[:2] + (4,) or roles.shape != feats.shape[:2]:
            raise ValueError(f"FeatureBatch shapes disagree: region_feats {tuple(feats.shape)}, region_boxes "
                             f"{tuple(boxes.shape)}, region_roles {tuple(roles.shape)}")
        if feats.shape[-1] != self.config.feat_dim:
            raise ValueError(f"region_feats has D={feats.shape[-1]}, model.feat_dim is {self.config.feat_dim}")
        h, valid = self.crb(feats, roles, boxes, (batch.source_bin_feat, batch.source_bin_box))   # (B, R, d), (B, R)
        if not capture_attention:       # figures index attention by region slot, so they keep all R slots
            h, boxes, valid = drop_empty_slots(h, boxes, valid)                    # (B, R', ...), R' <= R
        memory, captures = self.encoder(h, boxes, valid, capture_attention)        # (B, R', d)
        cross_kv = [(k, v.contiguous()) for k, v in                                   # (B, H, R', dk) each
                    (layer.cross_attn.project_kv(memory) for layer in self.decoder)]
        state: dict[str, Any] = {
            "memory": memory,
            "memory_mask": valid,
            "cross_kv": cross_kv,
            "cross_keys_t": [k.transpose(-2, -1).contiguous() for k, _ in cross_kv],  # (B, H, dk, R')
            "memory_bias": padding_bias(valid, memory.dtype),                      # (B, 1, 1, R')
            "memory_has_keys": query_has_keys(valid).to(memory.dtype),            # (B, 1, 1, 1)
            "capture_attention": capture_attention,
            "rows_per_sample": 1,
        }
        state.update(encoded_state(self.config, self.crb, self.plan, batch, memory))   # add-ons
        if capture_attention:
            state["encoder_attention"] = [{"weights": c.weights, "geo": c.geo} for c in captures]
        return state

    def aux_loss(self, state: dict[str, Any]) -> Tensor:
        """The add-ons' weighted auxiliary losses (the same-kind objective, the plan's BCE) summed; 0 without any
        (the paper's CRT)."""
        parts = [state[k] for k in ADDON_LOSSES if state.get(k) is not None]
        return torch.stack(parts).sum() if parts else super().aux_loss(state)

    # ---- decoder -------------------------------------------------------------------------------------------
    def _embed(self, tokens: Tensor, start: int, state: dict[str, Any] | None = None) -> Tensor:
        """tokens (B, T) at positions start..start+T-1 → (B, T, d): token embedding ×√d plus sinusoidal positions;
        position 0 (BOS) also gets the state's plan embedding with ``spatial_plan``."""
        pos = torch.arange(start, start + tokens.shape[1], device=tokens.device)
        x = self.token_embedding(tokens) * math.sqrt(self.config.d_model) + sinusoidal_positions(
            pos, self.config.d_model).to(self.token_embedding.weight.dtype)        # (B, T, d)
        if self.plan is not None and start == 0 and state is not None:           # add-ons: the plan on BOS
            x = torch.cat([with_plan(x[:, 0], plan_rows(state["plan"], x.shape[0]), self.plan.embedding)[:, None],
                           x[:, 1:]], dim=1)
        return self.embed_dropout(x)

    def generate(self, h_dec: Tensor) -> Tensor:
        """Eq. (12), the generator before its softmax: h_dec (..., d) → logits f_FC(h_g) (..., V); p(ŷ) = softmax of
        these (the loss, eq. (13), applies it)."""
        return self.generator(self.decoder_norm(h_dec))

    def decode_prefix(self, state: dict[str, Any], tokens: Tensor) -> Tensor:
        """Eqs. (10)-(12) over the whole prefix: tokens (B, T) → logits (B, T, V) (teacher forcing)."""
        x = self._embed(tokens, 0, state)                                          # (B, T, d)
        cross_kv, memory_mask = self._per_row(state)
        for layer, kv in zip(self.decoder, cross_kv):
            x, _, _ = layer(x, kv, memory_mask)
        return self.generate(x)                                                    # (B, T, V)

    def decode_step(self, prev_tokens: Tensor, step: int, state: dict[str, Any],
                    cache: Any | None) -> tuple[Tensor, Any]:
        """Eqs. (10)-(12) for one new position, through the KV cache: prev_tokens (rows,) → logits (rows, V)."""
        if (cache is None) != (step == 0):
            raise ValueError(f"decode_step: step {step} with {'no' if cache is None else 'a'} cache")
        c = self.config
        if cache is None:
            cache = kv_cache.new_cache(c.n_dec_layers, prev_tokens.shape[0], c.n_heads, c.d_model // c.n_heads,
                                       max(c.max_len, 1), self.token_embedding.weight)
            cache["positions"] = sinusoidal_positions(torch.arange(max(c.max_len, 1), device=prev_tokens.device),
                                                      c.d_model).to(self.token_embedding.weight.dtype)
        if cache["length"] != step:
            raise ValueError(f"decode_step: step {step} but the cache holds {cache['length']} positions")
        if step >= cache["positions"].shape[0]:
            cache["positions"] = sinusoidal_positions(torch.arange(2 * step + 1, device=prev_tokens.device),
                                                      c.d_model).to(self.token_embedding.weight.dtype)
        x = self.token_embedding(prev_tokens) * math.sqrt(c.d_model) + cache["positions"][step]
        if self.plan is not None and step == 0:                                    # add-ons: the plan on BOS
            x = with_plan(x, plan_rows(state["plan"], x.shape[0]), self.plan.embedding)
        x = self.embed_dropout(x)                                                  # (rows, d)
        capture = bool(state.get("capture_attention", False))
        if step == 0:   # a + 0 bias (no padding) and a · 1 (every sample has a key) change no bit: skip them
            cache["cross_bias"] = state["memory_bias"] if bool(state["memory_bias"].any()) else None
            has_keys = state["memory_has_keys"]
            cache["has_keys"] = None if bool((has_keys == 1).all()) else has_keys
        weights = []
        for i, (layer, (_, v), kt) in enumerate(zip(self.decoder, state["cross_kv"], state["cross_keys_t"])):
            x, w = layer.step(x, i, cache, kt, v, cache["cross_bias"], cache["has_keys"], capture)
            weights.append(w)                                                      # (rows, H, R)
        cache["length"] = step + 1
        if capture:
            cache["attention"] = torch.stack(weights, dim=1)                       # (rows, L, H, R)
        logits = self.generate(x)                                                  # (rows, V)
        return logits, cache

    # ---- decoding plumbing: n rows per sample, beam reordering -------------------------------------------------
    def expand_state(self, state: dict[str, Any], n: int) -> dict[str, Any]:
        """n decoder rows per sample that share the sample's encoder keys/values (not repeated; see
        ``kv_cache.grouped_cross_attention``)."""
        if n < 1:
            raise ValueError(f"expand_state: n must be >= 1, got {n}")
        return {**state, "rows_per_sample": int(state.get("rows_per_sample", 1)) * n}

    def reorder_cache(self, cache: Any, index: Tensor) -> Any:
        return kv_cache.reorder(cache, index)

    def _per_row(self, state: dict[str, Any]) -> tuple[list[tuple[Tensor, Tensor]], Tensor]:
        """The cross keys/values and memory mask repeated to one per decoder row (the full-prefix path)."""
        g = int(state.get("rows_per_sample", 1))
        if g == 1:
            return state["cross_kv"], state["memory_mask"]
        rep = lambda t: t.repeat_interleave(g, dim=0)  # noqa: E731
        return [(rep(k), rep(v)) for k, v in state["cross_kv"]], rep(state["memory_mask"])
