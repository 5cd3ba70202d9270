"""Is a run trained to its plateau? Read from its validation curve (``curves/valid.jsonl``: one point per
validation, ``{"epoch", "value", ...}``, ``value`` the selection metric, higher is better).

- :func:`plateau_epoch`: the first epoch at which the curve comes within ``tolerance`` (1%) of its best: where a
  method's plateau begins, which its epoch cap must lie well past.
- :func:`last_epoch_gain`: the best value of the run's last epoch against the best value by the end of the epoch
  before, as a relative gain; a run whose curve still rises stops with a large gain.
- :func:`converged`: the rule every run that sees the target must meet: it stopped on its patience rule, or its
  last epoch gained at most ``tolerance`` (2%).
- :func:`patience_stop`: where a patience rule would have stopped a curve recorded without one, and the best value
  it would have kept, so a rule can be chosen on long curves measured once.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

Point = Mapping[str, Any]


def _values(points: Sequence[Point]) -> list[tuple[float, float]]:
    if not points:
        raise ValueError("a validation curve needs at least one point")
    return [(float(p["epoch"]), float(p["value"])) for p in points]


def plateau_epoch(points: Sequence[Point], tolerance: float = 0.01) -> float:
    """The epoch of the first point within ``tolerance`` of the curve's best value (best × (1 − tolerance))."""
    curve = _values(points)
    best = max(v for _, v in curve)
    return next(e for e, v in curve if v >= best - abs(best) * tolerance)


def last_epoch_gain(points: Sequence[Point]) -> float | None:
    """(best of the last epoch − best up to one epoch before the end) / the latter; None for a run shorter than
    one epoch or one whose earlier best is not positive."""
    curve = _values(points)
    end = curve[-1][0]
    before = [v for e, v in curve if e <= end - 1.0 + 1e-9]
    if not before or max(before) <= 0:
        return None
    last = max(v for e, v in curve if e > end - 1.0 + 1e-9)
    return (max(last, max(before)) - max(before)) / max(before)


def converged(points: Sequence[Point], stop_reason: str, tolerance: float = 0.02) -> bool:
    """Stopped on its patience rule, or the last epoch gained at most ``tolerance`` over the epoch before."""
    if stop_reason == "patience":
        return True
    gain = last_epoch_gain(points)
    return gain is not None and gain <= tolerance


@dataclass(frozen=True)
class PatienceStop:
    epoch: float            # the epoch of the validation the rule stops after (the curve's last when it never does)
    best_value: float       # the best value seen by then (what the run would have kept)
    best_epoch: float
    stopped: bool           # False: the curve ended before the rule fired


def patience_stop(points: Sequence[Point], patience: int, min_evals: int = 0) -> PatienceStop:
    """Replay the patience rule of :func:`crt_core.training.plateau.patience_exhausted` on a recorded curve: stop
    after ``patience`` validations in a row without a new best, once at least ``min_evals`` were made."""
    curve = _values(points)
    best, best_epoch, since = float("-inf"), curve[0][0], 0
    for n, (epoch, value) in enumerate(curve, 1):
        if value > best:
            best, best_epoch, since = value, epoch, 0
        else:
            since += 1
        if n >= min_evals and since >= patience:
            return PatienceStop(epoch, best, best_epoch, True)
    return PatienceStop(curve[-1][0], best, best_epoch, False)
