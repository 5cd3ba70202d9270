"""The spatial plan (``ModelConfig.crt.spatial_plan``, this repository's option, not the paper's): decide first whether
the sentence must single its target out in space, then write it.

Cross-entropy alone does not teach the CRT *when* a spatial referring expression is needed: on the default corpus
the reference of a look-alike target carries one four times as often as another target's, yet the trained model
writes them at the same marginal rate for both, and beam search, which prefers the shortest likely sentence,
never writes one. The plan makes the decision a variable of its own, as control codes do in controllable
generation (Ficler & Goldberg 2017; Cornia et al. 2019, "Show, control and tell"):

- a plan head reads the encoder's target slot (and, with ``model.crt.relations``, the look-alike score: the largest
  similarity of another region to the target, :meth:`crt_core.models.relations.RelationInput.similarities`), or
  with ``model.crt.plan_inputs = "score"`` the look-alike score alone, and predicts z = "the instruction has a spatial
  expression",
  trained by binary cross-entropy on the label of the reference it is teacher-forced on (the label is read from
  the reference's text: :mod:`crt_core.training.labelled_batches`);
- the decoder's first input, BOS, gets the plan embedding e_z added: p(y | x, z). Teacher forcing uses the
  reference's z; decoding uses the head's prediction z = [σ(logit) > τ] (``model.crt.plan_threshold``, 0.5 unless
  chosen on the valid split: :func:`crt_core.training.labelled_batches.plan_threshold_on_valid`) unless the
  batch gives a plan.

The decoder then learns what a spatial sentence says given z = 1 from every such reference (a third of the
corpus), and the head learns when z = 1 is needed from the encoder's view of the scene (look-alikes, relations).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


PLAN_INPUTS = ("slot", "score")   # ModelConfig.crt.plan_inputs


class SpatialPlan(nn.Module):
    """Plan head h_V^targ (B, d) → logit (B,) and plan embedding z (rows,) long → e_z (rows, d).

    With ``reads_slot`` False (``model.crt.plan_inputs = "score"``) the head is a logistic regression on the extra
    inputs alone (the look-alike score), logit = softplus(w) · score + b: two parameters, so it cannot memorise the
    training objects through the target slot, and increasing in the score by construction, so a threshold chosen
    on valid is a threshold on the score itself. The slope is kept positive because an unconstrained one did not
    learn its sign: while the embedding is still untrained every score is high, so the slope first falls with the
    bias (the measurements behind both choices: docs/decisions.md)."""

    def __init__(self, d_model: int, threshold: float = 0.5, extra: int = 0, reads_slot: bool = True) -> None:
        super().__init__()
        if not 0.0 < threshold < 1.0:
            raise ValueError(f"model.crt.plan_threshold must be in (0, 1), got {threshold}")
        if not reads_slot and not extra:
            raise ValueError("a plan head that does not read the target slot needs the look-alike score "
                             "(model.crt.relations)")
        self.threshold = threshold
        self.extra = extra          # inputs beside the target slot (the relations' look-alike score)
        self.reads_slot = reads_slot
        self.head = (nn.Sequential(nn.Linear(d_model + extra, d_model), nn.ReLU(), nn.Linear(d_model, 1))
                     if reads_slot else nn.Linear(extra, 1))
        self.embedding = nn.Embedding(2, d_model)
        nn.init.normal_(self.embedding.weight, std=d_model ** -0.5)

    def logit(self, target_memory: Tensor, extra: Tensor | None = None) -> Tensor:
        """target_memory (B, d): the encoder output at the target slot, extra (B, extra) the head's other inputs
        → (B,) logit of z = 1."""
        x = target_memory.float()
        if self.extra:
            if extra is None or extra.shape != (x.shape[0], self.extra):
                raise ValueError(f"the plan head takes {self.extra} input(s) beside the target slot")
            if not self.reads_slot:                # increasing in the score: softplus(w) > 0
                return F.linear(extra.float(), F.softplus(self.head.weight), self.head.bias).squeeze(-1)
            x = torch.cat([x, extra.float()], dim=-1)
        return self.head(x).squeeze(-1)

    def choose(self, logit: Tensor, labels: Tensor | None) -> Tensor:
        """The plan the decoder is given: the labels when the batch has them (teacher forcing, or a plan chosen
        from outside), else the head's decision [σ(logit) > threshold] (``model.crt.plan_threshold``).
        → (B,) long."""
        if labels is not None:
            if labels.shape != logit.shape:
                raise ValueError(f"plan_labels has shape {tuple(labels.shape)}, expected {tuple(logit.shape)}")
            return labels.long()
        return (torch.sigmoid(logit) > self.threshold).long()


def plan_loss(logit: Tensor, labels: Tensor) -> Tensor:
    """Binary cross-entropy of the plan head: logit (B,), labels (B,) 0/1 → scalar (mean over the batch)."""
    return F.binary_cross_entropy_with_logits(logit.float(), labels.float())


def plan_rows(plan: Tensor, rows: int) -> Tensor:
    """The plan of each decoder row: plan (B,) → (rows,), rows = B · g with a sample's g rows adjacent (beam search
    and sampling keep them so)."""
    b = plan.shape[0]
    if rows % b:
        raise ValueError(f"plan_rows: {rows} decoder rows for {b} samples")
    return plan.repeat_interleave(rows // b) if rows != b else plan


def with_plan(x0: Tensor, plan: Tensor, embedding: nn.Embedding) -> Tensor:
    """The first decoder input plus the plan embedding: x0 (rows, d), plan (rows,) → (rows, d)."""
    return x0 + embedding(plan).to(x0.dtype)

