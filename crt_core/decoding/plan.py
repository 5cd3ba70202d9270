"""Decoding a spatial-plan model (``CaptionModel.plan``, :mod:`crt_core.models.spatial_plan`): its beam output is
the best finished beam whose own text agrees with the model's plan, the best beam when none does.

The plan is a decision of the model ("this sentence needs a spatial expression"), made by its encoder
(``model.encode(batch)["plan"]``, (B,) 0/1). A sentence's own label is read from its words by ``plan_label``
(:data:`PlanLabel`): the callers pass :func:`crt_core.evaluation.identification.plan_label`, the text label the
plan is trained on. It lives in evaluation, a layer below this one, because it is that layer's English parser
(the destination, target-phrase and spatial-expression rules) run on the words alone; the label is never the
identification checker.

:func:`beam_decode` is the model's own beam output, whichever model it is: the plan-consistent search for a model
with a plan, plain beam search otherwise. Validation, the test evaluation, ``crt generate`` and the reranking
study decode through it, so none of them asks whether the model has a plan.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import torch
import torch.nn.functional as F

from crt_core.data.vocab import Vocabulary
from crt_core.decoding.search import beam_search
from crt_core.models.base import CaptionModel, FeatureBatch
from crt_core.tokens import PAD_ID

PlanLabel = Callable[[str], int]     # a sentence → 1 when it has a spatial expression (evaluation.identification)


def beam_decode(model: CaptionModel, feats: FeatureBatch, vocab: Vocabulary, beam_size: int, max_len: int,
                length_penalty: float = 0.0, min_len: int = 0, widen_to: int | None = None,
                plan_label: PlanLabel | None = None) -> torch.Tensor:
    """The model's beam output → tokens (B, T): :func:`plan_consistent_beam_search` for a model with a plan
    (``plan_label`` is then required), :func:`~crt_core.decoding.search.beam_search` otherwise (``widen_to`` and
    ``plan_label`` unused)."""
    if model.plan is not None:
        if plan_label is None:
            raise ValueError("beam_decode: a spatial-plan model needs plan_label "
                             "(crt_core.evaluation.identification.plan_label) to choose the beam its plan allows")
        return plan_consistent_beam_search(model, feats, vocab, beam_size, max_len, length_penalty, min_len=min_len,
                                           widen_to=widen_to, plan_label=plan_label)
    return beam_search(model, feats, beam_size=beam_size, max_len=max_len, length_penalty=length_penalty,
                       min_len=min_len)


def plan_consistent_choice(candidates: Sequence[Sequence[str]], plans: Sequence[int],
                           plan_label: PlanLabel) -> list[int]:
    """For each sample, the index of the first candidate (best first) whose own text label (``plan_label``)
    agrees with the model's plan, 0 when none does. candidates: the finished beams of each sample, plans: its
    plan 0/1 (``state["plan"]``).

    The plan is a decision of the model, and a spatial-plan model's beam output honours it (the measurements
    behind this choice: docs/decisions.md). The text label is the training label, never the identification
    checker."""
    if len(candidates) != len(plans):
        raise ValueError(f"plan_consistent_choice: {len(candidates)} samples of candidates, {len(plans)} plans")
    picks = []
    for texts, plan in zip(candidates, plans):
        picks.append(next((i for i, t in enumerate(texts) if plan_label(t) == int(plan)), 0))
    return picks


def plan_consistent_beam_search(model: CaptionModel, feats: FeatureBatch, vocab: Vocabulary, beam_size: int,
                                max_len: int, length_penalty: float = 0.0, min_len: int = 0,
                                widen_to: int | None = None, *, plan_label: PlanLabel) -> torch.Tensor:
    """A spatial-plan model's beam output: per sample, the best finished beam whose text agrees with the model's
    plan (:func:`plan_consistent_choice`), the best beam when none does.

    ``widen_to`` (> beam_size, or None: off): the samples of which no beam agrees are searched again with this many
    beams, and take the best agreeing beam of that search when there is one; every other sample keeps its output
    of the first search, so a wider search changes only the outputs that disobeyed the plan. → tokens (B, T)."""
    with torch.no_grad():
        plans = model.encode(feats)["plan"].tolist()                                 # (B,)
    tokens, picks, agreed = _plan_consistent_pass(model, feats, vocab, plans, beam_size, max_len, length_penalty,
                                                  min_len, plan_label)
    rows = list(tokens[torch.arange(tokens.shape[0]), torch.tensor(picks, device=tokens.device)])  # B × (T,)
    failed = [i for i, ok in enumerate(agreed) if not ok]
    if widen_to is not None and widen_to > beam_size and failed:
        index = torch.tensor(failed, device=tokens.device)
        wide, wide_picks, wide_agreed = _plan_consistent_pass(model, feats.index_select(index), vocab,
                                                              [plans[i] for i in failed], widen_to, max_len,
                                                              length_penalty, min_len, plan_label)
        for row, (i, pick, ok) in enumerate(zip(failed, wide_picks, wide_agreed)):
            if ok:
                rows[i] = wide[row, pick]                                            # (T',)
    length = max(r.shape[0] for r in rows)
    return torch.stack([F.pad(r, (0, length - r.shape[0]), value=PAD_ID) for r in rows])   # (B, T)


def _plan_consistent_pass(model: CaptionModel, feats: FeatureBatch, vocab: Vocabulary, plans: Sequence[int],
                          beam_size: int, max_len: int, length_penalty: float, min_len: int, plan_label: PlanLabel
                          ) -> tuple[torch.Tensor, list[int], list[bool]]:
    """One beam search → (all beams (B, k, T), the pick per sample, whether the pick agrees with the plan)."""
    tokens, scores = beam_search(model, feats, beam_size=beam_size, max_len=max_len, length_penalty=length_penalty,
                                 min_len=min_len, return_scores=True, return_all=True)
    texts = [[vocab.decode(row) for row, sc in zip(rows, row_scores) if math.isfinite(sc)]
             for rows, row_scores in zip(tokens.cpu().tolist(), scores.cpu().tolist())]   # (B, ≤k) finished beams
    picks = plan_consistent_choice(texts, plans, plan_label)
    agreed = [bool(t) and plan_label(t[p]) == int(plan) for t, p, plan in zip(texts, picks, plans)]
    return tokens, picks, agreed
