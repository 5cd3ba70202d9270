"""The average of two sets of a model's weights: a run's best checkpoint and its final weights.

A run keeps as ``best.pt`` the validation point with the highest selection metric. On the default corpus (12
valid images) that choice is noisy: two checkpoints of the variant best half an epoch apart identified 37.1% and
26.8% of the look-alike test targets. Averaging the weights of two points of one trajectory (Izmailov et al. 2018,
"Averaging weights leads to wider optima and better generalization") gives one model between them. With
``train.average_best_last`` the training loop (:meth:`crt_core.training.loop._Run.average_best_and_final`)
scores the average of ``best.pt`` and the final weights with its own validation and keeps it as ``best.pt`` only
when it scores higher: the selection rule stays the run's own, never the identification checker. Measured on
the variant best, seeds 0-2 (results/experiments/issue25_disambiguation/average_checkpoints*.json).
"""
from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import Tensor


def average_states(a: Mapping[str, Tensor], b: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """(a + b) / 2 for every floating-point tensor, on ``b``'s device and dtype; other tensors (step counters,
    integer buffers) are ``b``'s. ValueError when the two do not hold the same names and shapes."""
    if set(a) != set(b):
        raise ValueError(f"average_states: the two states differ in names: {sorted(set(a) ^ set(b))[:5]}")
    out = {}
    for name, tb in b.items():
        ta = a[name]
        if ta.shape != tb.shape:
            raise ValueError(f"average_states: {name} has shape {tuple(ta.shape)} and {tuple(tb.shape)}")
        if torch.is_floating_point(tb):
            out[name] = (ta.to(device=tb.device, dtype=tb.dtype) + tb) / 2
        else:
            out[name] = tb.clone()
    return out
