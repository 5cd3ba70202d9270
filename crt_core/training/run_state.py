"""A run's bookkeeping that its checkpoint carries, and its curves on disk (:mod:`crt_core.training.loop`)."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from crt_core.paths import atomic_write_text


@dataclass
class RunState:
    """The loop's bookkeeping that a checkpoint carries (beside model, optimiser, data and RNG states)."""

    step: int = 0
    samples_seen: int = 0
    next_eval_at: int = 0
    best_value: float = -math.inf
    best_step: int = -1
    selection_metric: str | None = None
    selection_note: str | None = None          # why: the scorer's SPICE status
    loss_curve: list[dict[str, Any]] = field(default_factory=list)
    valid_curve: list[dict[str, Any]] = field(default_factory=list)
    loss_window: list[list[float]] = field(default_factory=list)   # [total, caption, aux] since the last log
    last_eval_step: int = -1
    best_epoch: float | None = None            # fractional epoch of the best checkpoint
    evals_since_best: int = 0                  # validations since the last new best (the patience counter)
    stop_reason: str | None = None             # "patience" | "epoch_cap" | "max_steps" once the run has stopped


def write_curves(run_dir: Path, state: RunState) -> None:
    curves = run_dir / "curves"
    curves.mkdir(parents=True, exist_ok=True)
    atomic_write_text(curves / "loss.jsonl", "".join(json.dumps(r) + "\n" for r in state.loss_curve))
    atomic_write_text(curves / "valid.jsonl", "".join(json.dumps(r) + "\n" for r in state.valid_curve))
