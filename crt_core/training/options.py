"""How one call of :func:`crt_core.training.train_run` runs (not what it trains: that is the profile's):
device, checkpoint and log cadence, validation scorer, progress bar, resuming, determinism and a step hook."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from crt_core.models.base import CaptionModel
from crt_core.training.validation import ScoreFn

StepHook = Callable[[int, CaptionModel], None]


@dataclass
class TrainOptions:
    """The run knobs of :func:`crt_core.training.train_run`; the defaults are a plain resumable run."""

    device: str | None = None
    """Device to train on; None = the profile's ``train.device``."""
    checkpoint_every: int | None = None
    """Write ``last.pt`` every this many optimiser steps (>= 1); None = ``train.checkpoint_every_steps``."""
    log_every: int = 10
    """Append a loss-curve record every this many steps (>= 1)."""
    score_fn: ScoreFn | None = None
    """``score_fn(candidates, references)`` scores validation; None = ``default_validation_scorer``."""
    progress: bool = True
    """Show a progress bar (on rank 0 only)."""
    resume: bool = True
    """Continue an existing ``last.pt`` (checked to be the same run); False removes the old outputs first."""
    eval_batch_size: int = 64
    """Queries decoded at a time during validation."""
    deterministic: bool | None = None
    """Turn on ``torch.use_deterministic_algorithms`` for the run; None = on CPU only."""
    step_hook: StepHook | None = None
    """``step_hook(step, model)`` after each step's checkpointing, on every rank, with the unwrapped model."""
