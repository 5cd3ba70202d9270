"""The training objective and the learning-rate schedule.

- :func:`caption_loss`: the paper's eq. (13), the NLL summed over tokens and averaged over samples.
- :func:`learning_rate`: ``constant`` (the paper's Table I) or ``noam`` (ORT's released recipe), recorded by
  :func:`schedule_record` in every run.
"""
from __future__ import annotations

from typing import Any

import torch.nn.functional as F
from torch import Tensor

from crt_core.config import TrainConfig
from crt_core.tokens import PAD_ID

SCHEDULES = ("constant", "noam")


def caption_loss(logits: Tensor, targets: Tensor, label_smoothing: float = 0.0) -> Tensor:
    """Eq. (13) of the paper: L = -(1/B) Σ_b Σ_t log p(y*_{b,t}), the NLL summed over tokens and averaged over
    samples; PAD targets are ignored.

    logits (B, T, V), targets (B, T) long → scalar. With ``label_smoothing`` ε the per-token term is the
    cross-entropy against (1-ε)·onehot + ε/V (PyTorch's definition), still summed over tokens / B.
    """
    if logits.dim() != 3 or targets.shape != logits.shape[:2]:
        raise ValueError(f"caption_loss: logits (B, T, V) and targets (B, T), got {tuple(logits.shape)} and "
                         f"{tuple(targets.shape)}")
    batch, _, vocab = logits.shape
    nll = F.cross_entropy(logits.reshape(-1, vocab).float(), targets.reshape(-1), ignore_index=PAD_ID,
                          reduction="sum", label_smoothing=label_smoothing)
    return nll / batch


def noam_factor(step: int, warmup: int) -> float:
    """Noam (Vaswani et al. 2017) normalised to peak 1: min(step^-0.5, step·warmup^-1.5)·warmup^0.5.

    It rises linearly to 1 at ``step == warmup`` and decays as sqrt(warmup/step) after. ``step`` is 1-based.
    """
    if step < 1 or warmup < 1:
        raise ValueError(f"noam_factor: step and warmup must be >= 1, got {step}, {warmup}")
    return min(step ** -0.5, step * warmup ** -1.5) * warmup ** 0.5


def learning_rate(train_cfg: TrainConfig, step: int) -> float:
    """The lr of optimiser step ``step`` (1-based): ``lr`` (constant) or ``lr · noam_factor(step, warmup)``."""
    if train_cfg.schedule == "constant":
        return train_cfg.lr
    if train_cfg.schedule == "noam":
        return train_cfg.lr * noam_factor(step, train_cfg.warmup)
    raise ValueError(f"train.schedule: unknown schedule {train_cfg.schedule!r}; choose one of {SCHEDULES}")


def schedule_record(train_cfg: TrainConfig) -> dict[str, Any]:
    """What every run records about its schedule."""
    learning_rate(train_cfg, 1)  # validates the name
    if train_cfg.schedule == "constant":
        return {"name": "constant", "lr": train_cfg.lr, "formula": "lr"}
    return {"name": "noam", "lr": train_cfg.lr, "warmup": train_cfg.warmup,
            "formula": "lr * min(step^-0.5, step * warmup^-1.5) * warmup^0.5 (step 1-based; peak lr at warmup)"}
