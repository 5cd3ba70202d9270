"""Relations the CRT can learn from few look-alikes (this repository's option, not the paper's).

The paper's CRB projects each region's crop feature on its own, so whether another region *looks like* the
target must be computed by attention from two independent projections, and the default corpus has only 641
look-alike training targets to learn that from (the encoder probe for "a look-alike is in the scene" stays at
chance). ``ModelConfig.crt.relations`` makes the relation explicit:

- ``"cosine"``: s_i = cos(x_V^targ, x_V^i), the cosine of the raw crop features;
- ``"learned"``: s_i = σ(τ · cos(f(x_V^targ), f(x_V^i)) + b), a learned same-kind embedding f
  (:class:`SameKindEmbedding`) trained by the pairwise objective :func:`same_kind_loss` over every labelled
  region pair of a batch (tens of thousands of pairs per epoch instead of a few hundred look-alike targets).
  The input the CRB gets is detached, so the embedding is shaped by the pairwise objective alone and its
  held-out AUC is what the captioner reads.

Each context slot i then adds W_rel [s_i, own_i] to h_V, where own_i flags the target's own detection among
the context (IoU with the target box >= :data:`OWN_DETECTION_IOU`: the detector-style context contains the
target), and the target slot adds W_any · max_{i not own} s_i, a direct "a look-alike is here" input.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from crt_core.config import ModelConfig
from crt_core.models.base import ROLE_CONTEXT, ROLE_TARGET
from crt_core.models.crb_hook import CRBAddon, CRBInputs

RELATION_KINDS = ("none", "cosine", "learned")
OWN_DETECTION_IOU = 0.5        # a context box this close to the target box is the target's own detection
UNLABELLED = -1                # region_kinds value of a region without a same-kind label (padding, bins, misses)


def box_iou_matrix(a: Tensor, b: Tensor) -> Tensor:
    """IoU of every box pair: a (..., N, 4), b (..., M, 4) normalised xyxy → (..., N, M); 0 for empty boxes."""
    lt = torch.maximum(a[..., :, None, :2], b[..., None, :, :2])                # (..., N, M, 2)
    rb = torch.minimum(a[..., :, None, 2:], b[..., None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)                                      # (..., N, M)
    area_a = (a[..., 2:] - a[..., :2]).clamp(min=0).prod(-1)                    # (..., N)
    area_b = (b[..., 2:] - b[..., :2]).clamp(min=0).prod(-1)                    # (..., M)
    union = area_a[..., :, None] + area_b[..., None, :] - inter
    return torch.where(union > 0, inter / union.clamp(min=1e-12), torch.zeros_like(inter))


def own_detection_flags(boxes: Tensor, roles: Tensor) -> Tensor:
    """boxes (B, R, 4), roles (B, R) → (B, R) bool: context slots whose box overlaps the target's box (slot of
    role target) by IoU >= OWN_DETECTION_IOU."""
    is_target = roles == ROLE_TARGET                                             # (B, R)
    target_box = (boxes * is_target[..., None].to(boxes.dtype)).sum(1, keepdim=True)   # (B, 1, 4)
    iou = box_iou_matrix(target_box, boxes)[:, 0]                               # (B, R)
    has_target = is_target.any(1, keepdim=True)                                  # (B, 1)
    return (roles == ROLE_CONTEXT) & (iou >= OWN_DETECTION_IOU) & has_target


class SameKindEmbedding(nn.Module):
    """f(x) = normalise(MLP(x)) and the same-kind logit τ · f(a)·f(b) + b of two crop features, symmetric in a, b
    by construction. feat_dim D → dim."""

    def __init__(self, feat_dim: int, dim: int, hidden: int = 128) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(feat_dim, hidden), nn.ReLU(), nn.Linear(hidden, dim))
        self.scale = nn.Parameter(torch.tensor(5.0))
        self.bias = nn.Parameter(torch.tensor(-2.0))

    def embed(self, feats: Tensor) -> Tensor:
        """(..., D) → (..., dim), unit length."""
        return F.normalize(self.mlp(feats), dim=-1)

    def pair_logits(self, ea: Tensor, eb: Tensor) -> Tensor:
        """Embeddings (N, dim), (M, dim) → same-kind logits (N, M)."""
        return self.scale * (ea @ eb.transpose(-2, -1)) + self.bias


def target_similarity(feats: Tensor, roles: Tensor, relations: str,
                      embedding: SameKindEmbedding | None) -> Tensor:
    """s_i of every slot against the target slot: feats (B, R, D), roles (B, R) → (B, R) in [-1, 1] (cosine) or
    [0, 1] (learned); 0 where the sample has no target slot."""
    is_target = (roles == ROLE_TARGET)[..., None].to(feats.dtype)               # (B, R, 1)
    target = (feats * is_target).sum(1, keepdim=True)                           # (B, 1, D)
    if relations == "cosine":
        return F.cosine_similarity(feats, target.expand_as(feats), dim=-1, eps=1e-8)
    if relations == "learned":
        if embedding is None:
            raise ValueError("model.crt.relations='learned' needs the same-kind embedding")
        e = embedding.embed(feats)                                               # (B, R, dim)
        et = (e * is_target).sum(1, keepdim=True)                               # (B, 1, dim)
        return torch.sigmoid(embedding.scale * (e * et).sum(-1) + embedding.bias)
    raise ValueError(f"model.crt.relations: {relations!r} is not one of {RELATION_KINDS}")


class RelationInput(nn.Module):
    """The CRB's relation term: context slots get W_rel [s_i, own_i], the target slot W_any · max_{i not own} s_i.
    feats (B, R, D), boxes (B, R, 4), roles (B, R) → (B, R, d_model), zero on other slots."""

    def __init__(self, relations: str, feat_dim: int, d_model: int, relation_dim: int) -> None:
        super().__init__()
        if relations not in RELATION_KINDS or relations == "none":
            raise ValueError(f"RelationInput: relations must be 'cosine' or 'learned', got {relations!r}")
        self.relations = relations
        self.embedding = SameKindEmbedding(feat_dim, relation_dim) if relations == "learned" else None
        self.context_term = nn.Linear(2, d_model)
        self.target_term = nn.Linear(1, d_model)

    def similarities(self, feats: Tensor, boxes: Tensor, roles: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """(s (B, R), own (B, R) bool, best (B, 1)): every slot's similarity to the target, the own-detection flags
        and the largest similarity of a context region other than the target's own detection (the floor of the
        similarity when there is none). No gradient reaches the embedding from here."""
        with torch.no_grad():   # the pairwise objective alone shapes the embedding (module docstring)
            s = target_similarity(feats.float(), roles, self.relations, self.embedding)   # (B, R)
        own = own_detection_flags(boxes, roles)                                  # (B, R) bool
        others = (roles == ROLE_CONTEXT) & ~own
        floor = -1.0 if self.relations == "cosine" else 0.0
        best = torch.where(others, s, torch.full_like(s, floor)).amax(1, keepdim=True)   # (B, 1)
        best = torch.where(others.any(1, keepdim=True), best, torch.full_like(best, floor))
        return s, own, best

    def forward(self, feats: Tensor, boxes: Tensor, roles: Tensor) -> Tensor:
        s, own, best = self.similarities(feats, boxes, roles)
        is_context = roles == ROLE_CONTEXT
        ctx = self.context_term(torch.stack([s, own.to(s.dtype)], -1))          # (B, R, d)
        tgt = self.target_term(best[..., None]).expand(-1, s.shape[1], -1)     # (B, R, d)
        return (ctx * is_context[..., None].to(ctx.dtype)
                + tgt * (roles == ROLE_TARGET)[..., None].to(ctx.dtype))


class RelationsInCRB(CRBAddon):
    """h_V + the relation term of :class:`RelationInput` (``crb.relation``) on every valid slot."""

    name = "relation"

    @staticmethod
    def enabled(config: ModelConfig) -> bool:
        return config.crt.relations != "none"

    def weights(self, config: ModelConfig) -> nn.Module:
        return RelationInput(config.crt.relations, config.feat_dim, config.d_model, config.crt.relation_dim)

    def add(self, crb: nn.Module, h: Tensor, x: CRBInputs) -> Tensor:
        """h (B, R, d) → h + W_rel [s, own] on the context slots, W_any · best on the target slot (B, R, d)."""
        if x.boxes is None:
            raise ValueError("model.crt.relations needs the region boxes (own-detection flag)")
        return h + (crb.relation(x.feats, x.boxes, x.roles) * x.valid[..., None]).to(h.dtype)   # (B, R, d)


def same_kind_loss(embedding: SameKindEmbedding, feats: Tensor, kinds: Tensor) -> tuple[Tensor, int]:
    """The pairwise same-kind objective: balanced binary cross-entropy over every pair of labelled regions of a
    batch (within and across images; a region is not paired with itself).

    feats (B, R, D), kinds (B, R) long, UNLABELLED (-1) for regions without a label → (loss, pairs). The loss
    is the mean of the positives' and the negatives' mean BCE, so the rare same-kind pairs weigh as much as the
    rest; a batch with no positive or no negative pair contributes only the class it has (0 with no pairs)."""
    keep = kinds.reshape(-1) >= 0
    x = feats.reshape(-1, feats.shape[-1])[keep].float()                      # (n, D)
    k = kinds.reshape(-1)[keep]                                                 # (n,)
    n = x.shape[0]
    if n < 2:
        return feats.new_zeros(()).float(), 0
    e = embedding.embed(x)                                                      # (n, dim)
    logits = embedding.pair_logits(e, e)                                        # (n, n)
    same = (k[:, None] == k[None, :]).float()
    off_diag = ~torch.eye(n, dtype=torch.bool, device=x.device)
    bce = F.binary_cross_entropy_with_logits(logits, same, reduction="none")
    pos, neg = (same > 0) & off_diag, (same == 0) & off_diag
    parts = [bce[m].mean() for m in (pos, neg) if bool(m.any())]
    return torch.stack(parts).mean(), int(off_diag.sum())
