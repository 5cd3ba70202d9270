"""Decoding one sentence per (image, object) and scoring it: periodic validation and the test evaluation.
"""
from __future__ import annotations

import math
from typing import Callable, Mapping, Sequence

import torch
import torch.nn.functional as F

from crt_core.config import DecodeConfig
from crt_core.data.records import Sample, Scene
from crt_core.data.vocab import Vocabulary
from crt_core.decoding.search import beam_search, greedy_decode
from crt_core.evaluation import metrics
from crt_core.decoding.rerank import Query
from crt_core.evaluation.metrics import selection_metric
from crt_core.models.base import CaptionModel
from crt_core.tokens import PAD_ID
from crt_core.training.distributed import autocast_context
from crt_core.training.feeder import GRID_METHODS, FeatureSource, store_batch
from crt_core.training.labelled_batches import plan_consistent_choice, plan_label

ScoreFn = Callable[[Mapping[str, str], Mapping[str, list[str]]], Mapping[str, float]]


def object_queries(scenes: Sequence[Scene]) -> list[Sample]:
    """One query per (image, object): what is decoded and scored (instruction_index 0 is a placeholder)."""
    return [Sample(s.image_file, oi, 0) for s in scenes for oi in range(len(s.objects))]


def queries_of(scenes: Sequence[Scene]) -> tuple[list[Sample], list[Query]]:
    """One query per (image, object) with its annotated destination: (samples for ``store.batch``, the
    :class:`~crt_core.decoding.rerank.Query` a listener must answer)."""
    samples = object_queries(scenes)
    by_name = {s.image_file: s for s in scenes}
    return samples, [Query(s.image_file, s.object_index, by_name[s.image_file].objects[s.object_index].dest_box)
                     for s in samples]


@torch.no_grad()
def generate_sentences(model: CaptionModel, store: FeatureSource, vocab: Vocabulary, queries: Sequence[Sample],
                       decode: DecodeConfig, device: torch.device, batch_size: int = 64,
                       beam: bool = True, autocast_bf16: bool = False) -> dict[str, str]:
    """Decode one sentence per query → {ref_key: sentence}. Greedy when ``beam`` is False or beam_size == 1.
    The grid is stacked only for the methods that read it (:data:`.feeder.GRID_METHODS`)."""
    was_training = model.training
    model.eval()
    out: dict[str, str] = {}
    try:
        for start in range(0, len(queries), batch_size):
            chunk = list(queries[start: start + batch_size])
            method = getattr(getattr(model, "config", None), "method", None)
            feats = store_batch(store, chunk, None if method is None else method in GRID_METHODS).to(device)
            with autocast_context(device, autocast_bf16):
                if beam and decode.beam_size > 1 and getattr(model, "plan", None) is not None:
                    tokens = plan_consistent_beam_search(model, feats, vocab, decode.beam_size, decode.max_len,
                                                         decode.length_penalty, widen_to=decode.plan_widen_to)
                elif beam and decode.beam_size > 1:
                    tokens = beam_search(model, feats, beam_size=decode.beam_size, max_len=decode.max_len,
                                         length_penalty=decode.length_penalty)
                else:
                    tokens = greedy_decode(model, feats, max_len=decode.max_len)
            tokens = tokens[0] if isinstance(tokens, tuple) else tokens                 # (B, T)
            for sample, row in zip(chunk, tokens.cpu().tolist()):
                out[sample.ref_key] = vocab.decode(row)
    finally:
        model.train(was_training)
    return out


def plan_consistent_beam_search(model: CaptionModel, feats, vocab: Vocabulary, beam_size: int, max_len: int,
                                length_penalty: float = 0.0, min_len: int = 0,
                                widen_to: int | None = None) -> torch.Tensor:
    """A spatial-plan model's beam output (the test evaluation and ``crt generate``): per sample, the best
    finished beam whose text agrees with the model's plan
    (:func:`crt_core.training.labelled_batches.plan_consistent_choice`), the best beam when none does.

    ``widen_to`` (> beam_size, or None: off): the samples of which no beam agrees are searched again with this many
    beams, and take the best agreeing beam of that search when there is one; every other sample keeps its output
    of the first search, so a wider search changes only the outputs that disobeyed the plan. → tokens (B, T)."""
    with torch.no_grad():
        plans = model.encode(feats)["plan"].tolist()                                 # (B,)
    tokens, picks, agreed = _plan_consistent_pass(model, feats, vocab, plans, beam_size, max_len, length_penalty,
                                                  min_len)
    rows = list(tokens[torch.arange(tokens.shape[0]), torch.tensor(picks, device=tokens.device)])  # B × (T,)
    failed = [i for i, ok in enumerate(agreed) if not ok]
    if widen_to is not None and widen_to > beam_size and failed:
        index = torch.tensor(failed, device=tokens.device)
        wide, wide_picks, wide_agreed = _plan_consistent_pass(model, feats.index_select(index), vocab,
                                                              [plans[i] for i in failed], widen_to, max_len,
                                                              length_penalty, min_len)
        for row, (i, pick, ok) in enumerate(zip(failed, wide_picks, wide_agreed)):
            if ok:
                rows[i] = wide[row, pick]                                            # (T',)
    length = max(r.shape[0] for r in rows)
    return torch.stack([F.pad(r, (0, length - r.shape[0]), value=PAD_ID) for r in rows])   # (B, T)


def _plan_consistent_pass(model: CaptionModel, feats, vocab: Vocabulary, plans: Sequence[int], beam_size: int,
                          max_len: int, length_penalty: float, min_len: int
                          ) -> tuple[torch.Tensor, list[int], list[bool]]:
    """One beam search → (all beams (B, k, T), the pick per sample, whether the pick agrees with the plan)."""
    tokens, scores = beam_search(model, feats, beam_size=beam_size, max_len=max_len, length_penalty=length_penalty,
                                 min_len=min_len, return_scores=True, return_all=True)
    texts = [[vocab.decode(row) for row, sc in zip(rows, row_scores) if math.isfinite(sc)]
             for rows, row_scores in zip(tokens.cpu().tolist(), scores.cpu().tolist())]   # (B, ≤k) finished beams
    picks = plan_consistent_choice(texts, plans)
    agreed = [bool(t) and plan_label(t[p]) == int(plan) for t, p, plan in zip(texts, picks, plans)]
    return tokens, picks, agreed


def default_validation_scorer() -> tuple[ScoreFn, tuple[str, ...], str]:
    """Score only what selection needs: SPICE and CIDEr-D when SPICE can run, else CIDEr-D with no Java start
    at all (:func:`crt_core.evaluation.metrics.fast_cider_d`).

    Returns (score function, metrics scored, SPICE status: "ok: ..." or why it is unavailable).
    """
    spice_ok, status = metrics.spice_status()
    if spice_ok:
        wanted = ("SPICE", "CIDEr-D")
        return (lambda c, r: metrics.score(c, r, metrics=wanted)), wanted, status
    return metrics.fast_cider_d, ("CIDEr-D",), status


def choose_selection_metric(result: Mapping[str, float]) -> str:
    return selection_metric(result)


def finite_scores(result: Mapping[str, float]) -> dict[str, float | None]:
    """JSON-safe copy of a score mapping (NaN → None)."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else float(v)) for k, v in result.items()}
