"""The disambiguation diagnostics that need the trained model, not only its beam output: what every CRT run adds
to its ``metrics.json`` beside :func:`crt_core.evaluation.disambiguation.disambiguation_scores`.

- **Samples** (:func:`sampled_disambiguation`): ``num`` sentences per test object drawn at temperature 1 with no
  nucleus cut (the model's own distribution). ``sampled_spatial_share_lookalike`` / ``_other`` are the spatial
  shares over all draws: a model that has learnt *when* a spatial expression is needed draws one more often for
  look-alike targets, even where beam search hides it. ``sampled_unique_id_any`` is the share of look-alike
  targets of which at least one draw singles the target out: how often the answer is among the candidates at all
  (what listener reranking can reach).
- **Encoder probe** (:func:`encoder_probes`): a linear probe on the encoder's target slot, fitted on the train
  objects and scored on the test objects (balanced accuracy ×100, chance 50): ``probe_lookalike`` asks "is a
  look-alike of the target in the scene?", ``probe_category`` (the positive control) the target's category.
  Both need the target stream.
- **True versus flipped direction** (:func:`crt_core.experiments.direction_preference.direction_preference`):
  over the look-alike test references whose target phrase says a direction, how often the model gives the
  reference a higher teacher-forced log-probability than the same sentence with the direction flipped
  (``direction_prefers_true`` ×100, chance 50) and over how many pairs (``direction_pairs``).

The grid runs them for CRT (g) and its variants (about 14-15 s a default-profile run on one thread, measured on
the 2-core AVX2 machine), not for the other conditions, to keep the main job's budget.

Every key is always present. Where a diagnostic cannot apply (no synthetic metadata, as on the real PFN-PIC; no
target stream; a method other than CRT) its values are None and ``run_diagnostics_status`` says why; nothing is
skipped silently. The labels of the probe and the checks come from the synthetic metadata, which is never used
for training or checkpoint selection.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import torch

from crt_core.config import MAX_LEN
from crt_core.data.records import Scene
from crt_core.decoding.search import sample_decode
from crt_core.evaluation.disambiguation import disambiguation_scores
from crt_core.evaluation.identification import identification_hits
from crt_core.evaluation.target_check import synthetic_meta
from crt_core.experiments.direction_preference import direction_preference
from crt_core.experiments.encoder_probe import labels_of, linear_probe, target_slot_states
from crt_core.models.base import CaptionModel
from crt_core.training.feeder import store_batch
from crt_core.training.validation import object_queries

SAMPLES_PER_OBJECT = 10          # draws per test object (the measurement of CRT (g): 10 at temperature 1)
SAMPLED_KEYS = ("sampled_spatial_share_lookalike", "sampled_spatial_share_other", "sampled_unique_id_any")
PROBE_KEYS = ("probe_lookalike", "probe_category")
DIRECTION_KEYS = ("direction_prefers_true", "direction_pairs")
KEYS = (*SAMPLED_KEYS, *PROBE_KEYS, *DIRECTION_KEYS)


def has_synthetic_metadata(scenes: Sequence[Scene]) -> bool:
    """True when every object of ``scenes`` carries the synthetic generator's metadata."""
    return all(synthetic_meta(o.extra) is not None for s in scenes for o in s.objects)


def sample_sentences(model: CaptionModel, data: Any, scenes: Sequence[Scene], num: int = SAMPLES_PER_OBJECT,
                     seed: int = 0, max_len: int = MAX_LEN, batch_size: int = 64) -> list[dict[str, str]]:
    """``num`` prediction sets {ref_key: sentence}, draw k of every (image, object) of ``scenes`` in set k;
    temperature 1, top_p 1 (plain sampling), a generator seeded with ``seed`` (the same seed, the same draws)."""
    generator = torch.Generator().manual_seed(seed)
    queries = object_queries(scenes)
    sets: list[dict[str, str]] = [{} for _ in range(num)]
    for start in range(0, len(queries), batch_size):
        chunk = queries[start: start + batch_size]
        tokens = sample_decode(model, store_batch(data.store, chunk, model.needs_grid), max_len=max_len, top_p=1.0,
                               num=num, generator=generator)                             # (B, num, T)
        for query, rows in zip(chunk, tokens.tolist()):
            for k, row in enumerate(rows):
                sets[k][query.ref_key] = data.vocab.decode(row)
    return sets


def sampled_disambiguation(sets: Sequence[dict[str, str]], scenes: Sequence[Scene]) -> dict[str, Any]:
    """The sampled keys of the module docstring from the prediction sets of :func:`sample_sentences`."""
    if not sets:
        raise ValueError("sampled_disambiguation: no prediction sets")
    scores = [disambiguation_scores(s, scenes) for s in sets]
    if scores[0]["spatial_share_lookalike"] is None:
        return {k: None for k in SAMPLED_KEYS}
    hits = [identification_hits(s, scenes) for s in sets]
    targets = set().union(*(h.keys() for h in hits))
    any_hit = [any(h.get(t, 0.0) > 0 for h in hits) for t in targets]
    mean = lambda key: sum(s[key] for s in scores) / len(scores)   # noqa: E731  equal counts per set: pooled share
    return {"sampled_spatial_share_lookalike": mean("spatial_share_lookalike"),
            "sampled_spatial_share_other": mean("spatial_share_other"),
            "sampled_unique_id_any": 100.0 * sum(any_hit) / len(any_hit) if any_hit else None}


def encoder_probes(model: CaptionModel, data: Any, train: Sequence[Scene], test: Sequence[Scene],
                   seed: int = 0) -> dict[str, Any]:
    """``probe_lookalike`` and ``probe_category``: test balanced accuracy (×100) of linear probes on the encoder's
    target slot fitted on ``train`` (:mod:`crt_core.experiments.encoder_probe`)."""
    train_x, test_x = target_slot_states(model, data, train), target_slot_states(model, data, test)
    out = {}
    for name in ("lookalike", "category"):
        fit = linear_probe(train_x, labels_of(train, name), test_x, labels_of(test, name), seed=seed)
        out[f"probe_{name}"] = fit["balanced_accuracy"]
    return out


def run_diagnostics(model: CaptionModel, data: Any, seed: int = 0, max_len: int = MAX_LEN,
                    num: int = SAMPLES_PER_OBJECT) -> dict[str, Any]:
    """All :data:`KEYS` for a trained model on ``data`` (train scenes for the probe, test scenes for the rest),
    plus ``run_diagnostics_status`` and ``run_diagnostics_seconds``."""
    t0 = time.perf_counter()
    out: dict[str, Any] = {k: None for k in KEYS}
    config = getattr(model, "config", None)
    method, streams = getattr(config, "method", None), tuple(getattr(config, "streams", ()))
    if not has_synthetic_metadata(data.train) or not has_synthetic_metadata(data.test):
        status = "n/a: the scenes carry no synthetic metadata (the checks and the probe labels need it)"
    elif method != "crt":
        status = f"n/a: method {method!r} (the diagnostics run for CRT runs)"
    else:
        was_training = model.training
        model.eval()
        try:
            out.update(sampled_disambiguation(sample_sentences(model, data, data.test, num, seed, max_len),
                                              data.test))
            d = direction_preference(model, data, data.test)
            out["direction_prefers_true"], out["direction_pairs"] = d["prefers_true"], d["pairs"]
            if "target" in streams:
                out.update(encoder_probes(model, data, data.train, data.test, seed))
                status = f"ok: {num} samples per test object, probes, {d['pairs']} direction pairs"
            else:
                status = (f"ok: {num} samples per test object, {d['pairs']} direction pairs; probes n/a (streams "
                          f"{'+'.join(streams)} hold no target slot)")
        finally:
            model.train(was_training)
    out["run_diagnostics_status"] = status
    out["run_diagnostics_seconds"] = round(time.perf_counter() - t0, 2)
    return out
