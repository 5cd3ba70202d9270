"""Does a model prefer the true direction? The true-versus-flipped test of issue-style diagnostics.

For every reference of a look-alike target whose target phrase says a direction ("the left red can"),
:func:`direction_preference` compares the model's teacher-forced log-probability of the reference with that of the
same sentence with the direction flipped ("the right red can"; bins untouched,
:func:`crt_core.evaluation.identification.flip_target_direction`). A model that knows where its target is prefers
the true one; one that cannot tell left from right (the paper's Λ, no position in h_V) is at chance, 50%.
Both sentences are tokenised the same way, so the comparison is of equal-length sequences.
"""
from __future__ import annotations

from typing import Any

import torch

from crt_core.data.records import Sample
from crt_core.data.vocab import encode_instructions
from crt_core.evaluation.disambiguation import spatial_lookalike_references
from crt_core.evaluation.identification import flip_target_direction
from crt_core.models.base import CaptionModel
from crt_core.training.scst import sequence_logprob


def direction_pairs(scenes: Any) -> list[tuple[Sample, str, str]]:
    """(sample, reference, flipped reference) for the look-alike references whose target phrase has a direction."""
    out = []
    for scene, i, text in spatial_lookalike_references(scenes):
        flipped = flip_target_direction(text)
        if flipped is not None:
            out.append((Sample(scene.image_file, i, scene.objects[i].instructions.index(text)), text, flipped))
    return out


def direction_preference(model: CaptionModel, data: Any, scenes: Any, batch_size: int = 64) -> dict[str, Any]:
    """{"pairs", "prefers_true" (×100), "mean_logprob_gap" (true − flipped, nats)}; None shares without pairs."""
    pairs = direction_pairs(scenes)
    if not pairs:
        return {"pairs": 0, "prefers_true": None, "mean_logprob_gap": None}
    model.eval()
    gaps: list[float] = []
    with torch.no_grad():
        for start in range(0, len(pairs), batch_size):
            chunk = pairs[start: start + batch_size]
            batch = data.store.batch([s for s, _, _ in chunk])
            true = encode_instructions(data.vocab, [t for _, t, _ in chunk])[:, 1:]        # (B, L) after BOS
            flip = encode_instructions(data.vocab, [f for _, _, f in chunk])[:, 1:]
            gaps += (sequence_logprob(model, batch, true) - sequence_logprob(model, batch, flip)).tolist()
    return {"pairs": len(gaps), "prefers_true": 100.0 * sum(g > 0 for g in gaps) / len(gaps),
            "mean_logprob_gap": sum(gaps) / len(gaps)}
