"""How far training moved ω_G (crt_core.report.teaching.geometry_drift): the start of a run is rebuilt exactly from its
checkpoint (a run whose learning rate moves nothing measures zero change and r = 1), a real run measures a
change, and the caption says what the numbers say, with a missing seed named."""
from __future__ import annotations

import dataclasses

import pandas as pd
import pytest
import torch

from crt_core.data.splits import samples_of
from crt_core.report.teaching.geometry_drift import GeometryDrift, drift_caption, initial_model, measure_geometry_drift
from crt_core.training.options import TrainOptions
from crt_core.training.loop import train_run
from crt_core.training.tiny import tiny_job, tiny_score


def _train(tmp_path, lr: float):
    profile, data = tiny_job(seed=0)
    profile.train = dataclasses.replace(profile.train, lr=lr, epochs={m: 1 for m in profile.train.epochs})
    run_dir = tmp_path / f"tiny_crt_g_s3_lr{lr}"
    train_run(profile, "crt", None, 3, run_dir, data, options=TrainOptions(score_fn=tiny_score, progress=False))
    return run_dir / "best.pt", data.store.batch(samples_of(data.test)[:6])


def test_a_run_that_moved_nothing_measures_no_change_so_the_start_is_rebuilt_exactly(tmp_path):
    checkpoint, batch = _train(tmp_path, 1e-30)           # Adam steps of 1e-30 leave float32 weights as they are
    drift = measure_geometry_drift(checkpoint, batch)
    assert drift.seed == 3 and drift.samples == 6 and drift.pairs > 0
    assert (drift.table["w_g_change"] == 0).all() and (drift.table["projection_change"] == 0).all()
    assert drift.table["omega_g_r"].to_numpy() == pytest.approx(1.0)
    trained, initial, _ = initial_model(checkpoint)
    for (name, a), (_, b) in zip(trained.state_dict().items(), initial.state_dict().items()):
        assert torch.allclose(a, b, rtol=0, atol=1e-25), name    # zero-initialised biases move by ~1e-30


def test_a_trained_run_measures_a_change(tmp_path):
    checkpoint, batch = _train(tmp_path, 5e-3)
    table = measure_geometry_drift(checkpoint, batch).table
    assert (table["w_g_change"] > 0).all() and (table["projection_change"] > 0).all()


def _drift(w_g: float, projections: float, r: float) -> GeometryDrift:
    table = pd.DataFrame([{"layer": 1, "w_g_change": w_g, "projection_change": projections, "omega_g_r": r},
                          {"layer": 2, "w_g_change": w_g / 2, "projection_change": projections, "omega_g_r": r}])
    return GeometryDrift("default_crt_g_s0", 1952, 0, 16, 12_000, table.set_index("layer"))


def test_the_caption_says_whether_omega_g_kept_its_pattern_and_moved_slower_than_the_projections():
    kept = drift_caption(_drift(0.05, 0.4, 0.99)).sentences
    assert "step 1952" in kept[0] and "12,000" in kept[0]
    assert kept[1] == ("Encoder layer 1: W_G (eq. 3) moved 5.0% of its initial size, the visual projections W_qe, "
                       "W_ke, W_ve (eq. 4) 40.0%; ω_G correlates r = 0.99 with its initial value.")
    assert "keeps its initial pattern in every layer (r at least 0.99)" in kept[3]
    assert "less than half as far" in kept[4] and "at most 0.12 × as far" in kept[4]
    moved = drift_caption(_drift(0.6, 0.4, 0.3)).sentences
    assert "changed its pattern in layer 1 (r = 0.30)" in moved[3] and "1.50 × as far" in moved[4]


def test_a_checkpoint_without_its_seed_is_named(tmp_path, monkeypatch):
    from crt_core.report.teaching import geometry_drift

    monkeypatch.setattr(geometry_drift, "load_run_model", lambda path: (None, None, {"run_config": {}}))
    with pytest.raises(ValueError, match=r"best.pt: field 'run_config.seed' is missing"):
        initial_model(tmp_path / "best.pt")
