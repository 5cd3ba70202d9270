"""Decoding one sentence per (image, object) and scoring it: periodic validation and the test evaluation.
"""
from __future__ import annotations

import math
from typing import Callable, Mapping, Sequence

import torch

from crt_core.config import DecodeConfig
from crt_core.data.records import Sample, Scene
from crt_core.data.vocab import Vocabulary
from crt_core.decoding.plan import beam_decode
from crt_core.decoding.rerank import Query
from crt_core.decoding.search import greedy_decode
from crt_core.evaluation import metrics
from crt_core.evaluation.identification import plan_label
from crt_core.evaluation.metrics import selection_metric
from crt_core.models.base import CaptionModel
from crt_core.training.distributed import autocast_context
from crt_core.training.feeder import FeatureSource, store_batch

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
    """Decode one sentence per query → {ref_key: sentence}. Greedy when ``beam`` is False or beam_size == 1, else
    the model's own beam output (:func:`crt_core.decoding.plan.beam_decode`: plan-consistent for a spatial-plan
    model). The grid is stacked only for a model that reads it (``model.needs_grid``)."""
    was_training = model.training
    model.eval()
    out: dict[str, str] = {}
    try:
        for start in range(0, len(queries), batch_size):
            chunk = list(queries[start: start + batch_size])
            feats = store_batch(store, chunk, model.needs_grid).to(device)
            with autocast_context(device, autocast_bf16):
                if beam and decode.beam_size > 1:
                    tokens = beam_decode(model, feats, vocab, decode.beam_size, decode.max_len, decode.length_penalty,
                                         widen_to=decode.plan_widen_to, plan_label=plan_label)
                else:
                    tokens = greedy_decode(model, feats, max_len=decode.max_len)
            tokens = tokens[0] if isinstance(tokens, tuple) else tokens                 # (B, T)
            for sample, row in zip(chunk, tokens.cpu().tolist()):
                out[sample.ref_key] = vocab.decode(row)
    finally:
        model.train(was_training)
    return out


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
