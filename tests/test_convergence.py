"""The plateau reading of a validation curve: where it comes within 1% of its best, what its last epoch gained,
and where a patience rule replayed on it stops (the same rule as the training loop's)."""
from __future__ import annotations

import pytest

from crt_core.config import TrainConfig
from crt_core.evaluation.convergence import converged, last_epoch_gain, patience_stop, plateau_epoch
from crt_core.training.plateau import patience_exhausted


def _curve(values, per_epoch=4):
    return [{"epoch": (i + 1) / per_epoch, "value": v} for i, v in enumerate(values)]


RISING = _curve([10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 110, 120])          # 3 epochs, still climbing
FLAT = _curve([10, 50, 90, 98, 99, 100, 99.5, 99.8, 100, 99.9, 99.7, 100])      # plateau from epoch 1.25


def test_plateau_epoch_is_the_first_point_within_tolerance_of_the_best():
    assert plateau_epoch(FLAT) == 1.25                # 99 >= 100 * 0.99 (98 is not)
    assert plateau_epoch(FLAT, tolerance=0.0) == 1.5  # the first 100
    assert plateau_epoch(RISING) == 3.0


def test_last_epoch_gain_compares_the_last_epoch_with_the_best_one_epoch_earlier():
    assert last_epoch_gain(RISING) == pytest.approx((120 - 80) / 80)
    assert last_epoch_gain(FLAT) == pytest.approx(0.0)
    assert last_epoch_gain(_curve([1, 2, 3])) is None          # shorter than an epoch


def test_converged_means_stopped_on_patience_or_a_flat_last_epoch():
    assert converged(FLAT, "epoch_cap") and converged(RISING, "patience")
    assert not converged(RISING, "epoch_cap")
    assert converged(_curve([10, 50, 90, 100, 100, 101, 101.5, 101.9]), "epoch_cap")      # +1.9% in its last epoch
    assert not converged(_curve([10, 50, 90, 100, 100, 101, 101.5, 102.1]), "epoch_cap")


def test_replayed_patience_stops_where_the_training_loop_would():
    values = [10, 20, 15, 25, 24, 23, 22, 30, 29, 28, 27, 26]
    cfg = TrainConfig(patience=3, min_evals=2)
    best, since, loop_stop = float("-inf"), 0, None
    for n, v in enumerate(values, 1):                            # the loop's counters
        best, since = (v, 0) if v > best else (best, since + 1)
        if patience_exhausted(cfg, n, since):
            loop_stop = n
            break
    stop = patience_stop(_curve(values), patience=3, min_evals=2)
    assert stop.stopped and stop.epoch == loop_stop / 4 and stop.best_value == 25 and stop.best_epoch == 1.0
    late = patience_stop(_curve(values), patience=3, min_evals=13)      # more than the curve has
    assert not late.stopped and late.best_value == 30 and late.best_epoch == 2.0
