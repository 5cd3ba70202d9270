"""crt_core.report.teaching.explain's teaching helpers: the context is described from the configuration the runs read
(either mode), the target's own detection is found where the feature store puts it, the crops figure shows every
region the model reads, and notebook 02's ORT exercise has a check computed by the model itself that the
teacher's solution, computed by hand, agrees with."""
from __future__ import annotations

import dataclasses

import pytest
import torch

from crt_core.bench.feature_cache import make_synthetic_scenes
from crt_core.config import DataConfig, FeatureConfig, get_profile
from crt_core.data.bins import quadrant_bins
from crt_core.features.detector import simulate_detections
from crt_core.features.regions import scene_context_boxes
from crt_core.models import build_model
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET, FeatureBatch
from crt_core.report.teaching.exercise_solutions import SOLUTIONS
from crt_core.report.teaching.explain import (context_description, crops_as_read, omega_g_under, size_term_direction,
                                              target_copy, target_copy_sentence)

W, H = 160, 126


def test_the_context_is_described_from_its_mode():
    detector = context_description(DataConfig(context="detector", max_context=30, detector_iou=0.85))
    assert "the target included" in detector and "N = 30" in detector and "reading order" in detector
    assert "0.85" in detector and "nearest" not in detector
    nearest = context_description(DataConfig(context="annotated_nearest", max_context=12))
    assert "nearest" in nearest and "not among them" in nearest and "N = 12" in nearest
    with pytest.raises(ValueError, match="data.context"):
        context_description(DataConfig(context="banana"))


def test_the_targets_copy_is_the_context_region_the_store_crops(tmp_path):
    scene = make_synthetic_scenes(tmp_path, n_images=1, n_objects=6, width=W, height=H)[0]
    cfg = DataConfig(context="detector", detector_miss_rate=0.0)
    boxes = [o.bbox for o in scene.objects]
    context = scene_context_boxes(scene.image_file, boxes, 2, cfg, W, H)      # what the feature store crops
    k, box = target_copy(scene, 2, cfg, W, H)
    assert context[k] == box and simulate_detections(scene.image_file, boxes, W, H, cfg).source[k] == 2
    assert f"context region {k + 1}" in target_copy_sentence(scene, 2, cfg, W, H)
    assert target_copy(scene, 2, dataclasses.replace(cfg, max_context=k), W, H) is None     # cut off by N
    nearest = DataConfig(context="annotated_nearest")
    assert target_copy(scene, 2, nearest, W, H) is None
    assert "appears once" in target_copy_sentence(scene, 2, nearest, W, H)
    crops = crops_as_read(torch.rand(3, H, W), scene, 2, quadrant_bins(0, 0, W, H),
                          FeatureConfig(crop_size=16), cfg)
    assert len(crops) == 2 + len(context)                  # every region the model reads, none left out
    assert crops[2 + k][0] == f"context {k + 1} (target's copy)"
    assert [label for label, _ in crops[:2]] == ["target", f"destination ({scene.objects[2].dest_box})"]


def _one_sample(n: int = 5, pad: int = 3, feat_dim: int = 8) -> FeatureBatch:
    g = torch.Generator().manual_seed(0)
    xy = torch.rand(n, 2, generator=g) * 0.6
    boxes = torch.cat([xy, xy + 0.05 + 0.3 * torch.rand(n, 2, generator=g)], dim=1)           # (n, 4)
    boxes = torch.cat([boxes, torch.zeros(pad, 4)])[None]                                        # (1, R, 4)
    roles = torch.tensor([[ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * (n - 2) + [ROLE_PAD] * pad])
    feats = torch.randn(1, n + pad, feat_dim, generator=g)
    return FeatureBatch(region_feats=feats, region_boxes=boxes, region_roles=roles, target_feat=feats[:, 0],
                        target_box=boxes[:, 0])


def test_the_ort_exercise_checks_agree_with_the_teachers_solutions():
    cfg = get_profile("smoke").model
    torch.manual_seed(0)
    model = build_model(dataclasses.replace(cfg, vocab_size=20, feat_dim=8)).eval()
    batch = _one_sample()
    real = batch.region_boxes[0, :5]
    assert size_term_direction(real) == SOLUTIONS["02.ort_size_terms"](boxes=real) == "smaller"
    paper, ort = omega_g_under(model, batch, "paper"), omega_g_under(model, batch, "ort")
    assert paper.shape == (cfg.n_heads, 5, 5) and not torch.allclose(paper, ort)
    with torch.no_grad():
        captured = model.encode(batch, capture_attention=True)["encoder_attention"][0]["geo"][0]
    assert torch.allclose(paper, captured[:, :5, :5])           # the model's own eq. (3) on the real regions
    by_hand = SOLUTIONS["02.ort_omega_change"](boxes=real, w_g=model.encoder.layers[0].attn.w_g,
                                               geo_dim=cfg.geo_dim)
    assert by_hand == pytest.approx(float((ort - paper)[0].abs().max()), rel=1e-4)
