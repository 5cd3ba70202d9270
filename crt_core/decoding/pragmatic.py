"""The speaker as its own listener: which object of the scene would the speaker itself have been describing?

A trained speaker p_S(y | t, d) scores a sentence y for every annotated object j of the scene as the target (the
destination d kept). Normalising over the objects gives a listener with no training and no parameters of its own
(the "introspective speaker" of Vedantam et al. 2017, "Context-aware captions from context-agnostic supervision";
the base listener L0 of Andreas & Klein 2016 and Cohn-Gordon et al. 2018):

    L_S(t | y, d, scene) = p_S(y | t, d) / Σ_j p_S(y | j, d)        (unnumbered; j over the annotated objects)

A sentence that fits the target's look-alike as well as the target gets L_S ≈ 1/2 or less; one whose spatial
expression is true only of the target gets L_S → 1, as far as the speaker has learned what its words mean.
Reranking with it (:func:`pragmatic_select`) adds λ · log L_S to the speaker score of each candidate, as the
trained-listener reranking of :mod:`crt_core.decoding.rerank` does. It is trained on the train split only (it is
the speaker), never on the identification checker.

Cost: one encoding per (query, object) and one teacher-forced decoding of every candidate for each, batched.
"""
from __future__ import annotations

from typing import Any, Sequence

import torch
from torch import Tensor

from crt_core.decoding.rerank import Query
from crt_core.decoding.search import length_penalty_factor
from crt_core.features.regions import stack_batch
from crt_core.models.base import CaptionModel
from crt_core.tokens import BOS_ID, EOS_ID, PAD_ID


@torch.no_grad()
def candidate_logprobs(model: CaptionModel, batch: Any, tokens: Tensor) -> Tensor:
    """log p_S of each of C candidates for each of B rows, teacher-forced up to and including EOS (no length
    normalisation): batch of B rows, tokens (B, C, T) after BOS → (B, C); -inf for a candidate without EOS.
    The encoder runs once per row (``expand_state``), not once per candidate."""
    b, c, t = tokens.shape
    state = model.expand_state(model.encode(batch), c)
    flat = tokens.reshape(b * c, t)
    seq = torch.cat([torch.full_like(flat[:, :1], BOS_ID), flat], dim=1)          # (B·C, 1 + T)
    logp = torch.log_softmax(model.decode_prefix(state, seq[:, :-1]).float(), dim=-1)   # (B·C, T, V)
    tok_lp = logp.gather(2, flat[..., None])[..., 0]                              # (B·C, T)
    live = flat != PAD_ID
    total = (tok_lp * live).sum(dim=1)
    return total.masked_fill(~(flat == EOS_ID).any(dim=1), float("-inf")).view(b, c)


@torch.no_grad()
def speaker_listener_logprob(model: CaptionModel, store: Any, queries: Sequence[Query], tokens: Tensor,
                             rows_per_batch: int = 256) -> tuple[Tensor, Tensor]:
    """log L_S(target | y) of every candidate (eq. above) → (B, C), and whether the speaker-listener's argmax over
    the objects is the target (B, C) bool. tokens (B, C, T) are the candidates after BOS of each query; ``store``
    is a FeatureStore (``object_regions``, ``scenes``). A candidate without EOS gets -inf and False."""
    b, c, _ = tokens.shape
    if len(queries) != b:
        raise ValueError(f"speaker_listener_logprob: {len(queries)} queries for {b} rows of candidates")
    was_training = model.training
    model.eval()
    device = tokens.device
    pairs = [(qi, j) for qi, q in enumerate(queries) for j in range(len(store.scenes[q.image_file].objects))]
    scores = torch.empty(len(pairs), c)
    try:
        for start in range(0, len(pairs), rows_per_batch):
            chunk = pairs[start:start + rows_per_batch]
            rows = [store.object_regions(queries[qi].image_file, j, queries[qi].dest) for qi, j in chunk]
            index = torch.tensor([qi for qi, _ in chunk], device=device)
            batch = stack_batch(rows)
            if hasattr(store, "with_source_bins"):       # the bin holding each object (model.crt.source_bin)
                batch = store.with_source_bins(batch, [(queries[qi].image_file, j) for qi, j in chunk])
            scores[start:start + len(chunk)] = candidate_logprobs(model, batch.to(device),
                                                                  tokens.index_select(0, index)).cpu()
    finally:
        model.train(was_training)
    out = torch.full((b, c), float("-inf"))
    picks = torch.zeros(b, c, dtype=torch.bool)
    start = 0
    for qi, q in enumerate(queries):
        n = len(store.scenes[q.image_file].objects)
        block = scores[start:start + n]                                           # (n objects, C)
        start += n
        finite = torch.isfinite(block[q.target])                                   # (C,)
        lse = torch.logsumexp(block, dim=0)
        out[qi] = torch.where(finite, block[q.target] - lse, out[qi])
        picks[qi] = finite & (block.argmax(dim=0) == q.target)
    return out.to(device), picks.to(device)


def pragmatic_scores(speaker_lp: Tensor, lengths: Tensor, listener_lp: Tensor, lam: float,
                     length_penalty: float = 0.0) -> Tensor:
    """The reranking score log p_S(y | t) / lp(|y|) + λ · log L_S(t | y): (B, C) each (lengths (B, C) tokens up
    to EOS) → (B, C); λ = 0 is the speaker's own ranking."""
    speaker = speaker_lp / length_penalty_factor(lengths, length_penalty)
    return speaker if lam == 0.0 else speaker + lam * listener_lp
