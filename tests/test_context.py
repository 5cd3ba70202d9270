"""Context regions as a detector sees them (DataConfig.context = "detector") beside the old "annotated_nearest":
target independence, the N = 30 cap, the stated IoU and miss rate, the cache, and the user-image path."""
from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
import torch

from crt_core.config import DataConfig, FeatureConfig
from crt_core.data.records import BBox, Sample
from crt_core.bench.feature_cache import make_synthetic_scenes
from crt_core.features import (context_order, features_for_query, load_backbone, load_or_build_features,
                               query_context, reading_order, simulate_detections)
from crt_core.features.cache import cache_key_fields, scene_detections
from crt_core.features.detector import box_iou, jitter_sigma
from crt_core.models.base import ROLE_CONTEXT

pytestmark = pytest.mark.usefixtures("one_torch_thread")

W, H = 320, 252


def feat_cfg(tmp: Path) -> FeatureConfig:
    return FeatureConfig(crop_size=32, grid_size=(64, 64), batch_size=64, cache_dir=str(tmp / "cache"))


def random_boxes(rng: random.Random, n: int) -> list[BBox]:
    out = []
    for _ in range(n):
        bw, bh = rng.uniform(20, 60), rng.uniform(20, 60)
        out.append(BBox(rng.uniform(10, W - bw - 10), rng.uniform(10, H - bh - 10), bw, bh))
    return out


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    """Two images of 6 objects and one of 40; a detector-mode and an annotated-mode store of the same scenes."""
    root = tmp_path_factory.mktemp("ctx")
    scenes = make_synthetic_scenes(root, n_images=2, n_objects=6, width=W, height=H, seed=3)
    crowded = make_synthetic_scenes(root / "crowded", n_images=1, n_objects=40, width=W, height=H, seed=4)[0]
    crowded.image_file = "crowded.png"
    Path(crowded.image_path).rename(root / "image_file" / "crowded.png")
    crowded.image_path = str(root / "image_file" / "crowded.png")
    scenes.append(crowded)
    det = load_or_build_features(scenes, root, feat_cfg(root), DataConfig(), with_grid=False, progress=False)
    old = load_or_build_features(scenes, root, feat_cfg(root), DataConfig(context="annotated_nearest"),
                                 with_grid=False, progress=False)
    return root, scenes, det, old


def test_context_block_is_the_same_whichever_object_is_the_target(stores):
    _, scenes, det, _ = stores
    for scene in scenes:
        n = len(scene.objects)
        b = det.batch([Sample(scene.image_file, i, 0) for i in range(n)])
        ctx = b.region_roles == ROLE_CONTEXT                                        # (n, R)
        assert torch.equal(ctx, ctx[:1].expand_as(ctx))
        for field in (b.region_feats, b.region_boxes):
            assert torch.equal(field[:, 2:], field[:1, 2:].expand_as(field[:, 2:]))   # context block identical
        assert not torch.equal(b.region_feats[0, 0], b.region_feats[1, 0])          # the target stream differs


def test_the_target_is_among_its_context_as_a_jittered_detection(stores):
    _, scenes, det, _ = stores
    f = det.images[scenes[0].image_file]
    source = f.context_source.tolist()
    for i in range(len(scenes[0].objects)):
        if i in source:     # not missed: its detection is another crop of the same object, close to its own
            k = source.index(i)
            assert box_iou_norm(f.context_boxes[k], f.object_boxes[i]) > 0.5
            assert not torch.equal(f.context_feats[k], f.object_feats[i])


def box_iou_norm(a: torch.Tensor, b: torch.Tensor) -> float:
    return box_iou(BBox(a[0], a[1], a[2] - a[0], a[3] - a[1]), BBox(b[0], b[1], b[2] - b[0], b[3] - b[1]))


def test_a_scene_with_more_than_30_objects_keeps_30_in_reading_order(stores):
    _, scenes, det, old = stores
    crowded = scenes[-1]
    f = det.images[crowded.image_file]
    assert f.context_feats.shape[0] > 30                          # all detections are stored, the cap is at batch
    b = det.batch([Sample(crowded.image_file, 0, 0), Sample(crowded.image_file, 39, 0)])
    assert b.region_feats.shape[1] == 32 and ((b.region_roles == ROLE_CONTEXT).sum(1) == 30).all()
    assert torch.equal(b.region_boxes[0, 2:], f.context_boxes[:30])
    centres = (b.region_boxes[0, 2:, :2] + b.region_boxes[0, 2:, 2:]) / 2                # (30, 2) x, y
    assert (centres[1:, 1] >= centres[:-1, 1]).all()              # top to bottom
    assert det.provenance["context"]["images_over_max_context"] == 1
    ob = old.batch([Sample(crowded.image_file, 0, 0)])
    assert (ob.region_roles == ROLE_CONTEXT).sum() == 30
    boxes = random_boxes(random.Random(0), 40)
    assert len(query_context(boxes[0], boxes[1:], DataConfig())) == 30
    assert len(query_context(boxes[0], boxes[1:], DataConfig(context="annotated_nearest"))) == 30


def test_old_mode_gives_the_old_nearest_first_order(stores):
    _, scenes, _, old = stores
    scene = scenes[0]
    f = old.images[scene.image_file]
    boxes = [o.bbox for o in scene.objects]
    b = old.batch([Sample(scene.image_file, i, 0) for i in range(len(boxes))])
    for i in range(len(boxes)):
        order = context_order(i, boxes, 30)
        assert i not in order
        assert torch.equal(b.region_feats[i, 2:2 + len(order)], f.object_feats[order])
    assert not torch.equal(b.region_feats[0, 2:], b.region_feats[1, 2:])            # target-dependent
    assert old.provenance["context"]["mode"] == "annotated_nearest" and f.context_feats is None


def test_mean_iou_and_miss_rate_near_the_stated_values():
    rng = random.Random(1)
    for iou, miss in ((0.85, 0.03), (0.7, 0.1)):
        cfg = DataConfig(detector_iou=iou, detector_miss_rate=miss)
        ious, n_obj, n_det = [], 0, 0
        for k in range(400):
            boxes = random_boxes(rng, 10)
            d = simulate_detections(f"{k}.png", boxes, W, H, cfg)
            ious += [box_iou(b, boxes[s]) for b, s in zip(d.boxes, d.source)]
            n_obj, n_det = n_obj + len(boxes), n_det + len(d.boxes)
        assert abs(np.mean(ious) - iou) < 0.01
        assert abs((1 - n_det / n_obj) - miss) < 0.012            # 4,000 objects: 3 standard errors at 10 %
    assert jitter_sigma(1.0) == 0.0 and 0.03 < jitter_sigma(0.85) < 0.07


def test_detections_are_deterministic_per_image_and_seed():
    boxes = random_boxes(random.Random(2), 12)
    a = simulate_detections("a.png", boxes, W, H, DataConfig())
    assert a.boxes == simulate_detections("a.png", boxes, W, H, DataConfig()).boxes
    assert a.boxes != simulate_detections("b.png", boxes, W, H, DataConfig()).boxes
    assert a.boxes != simulate_detections("a.png", boxes, W, H, DataConfig(detector_seed=1)).boxes
    assert a.boxes == [a.boxes[i] for i in reading_order(a.boxes)]
    for b in a.boxes:
        assert 0 <= b.x and 0 <= b.y and b.x + b.width <= W and b.y + b.height <= H and b.width >= 1


def test_cache_key_covers_the_detector_and_keeps_the_old_key(stores):
    root, scenes, det, old = stores
    cfg = feat_cfg(root)
    weights = {"backbone": "efficientnet_lite0", "weights_sha256": "x", "random_seed": None}
    plain = cache_key_fields(scenes, root, cfg, weights, False)
    ann = DataConfig(context="annotated_nearest")
    assert cache_key_fields(scenes, root, cfg, weights, False, scene_detections(scenes, root, ann), ann) == plain
    d1 = cache_key_fields(scenes, root, cfg, weights, False, scene_detections(scenes, root, DataConfig()),
                          DataConfig())
    other = DataConfig(detector_iou=0.8)
    d2 = cache_key_fields(scenes, root, cfg, weights, False, scene_detections(scenes, root, other), other)
    assert "context" not in plain and d1 != plain and d1["context"] != d2["context"]
    assert det.provenance["cache_key"] != old.provenance["cache_key"]
    again = load_or_build_features(scenes, root, cfg, DataConfig(max_context=5), with_grid=False, progress=False)
    assert again.provenance["cache_hit"] and again.provenance["cache_key"] == det.provenance["cache_key"]
    for name, f in det.images.items():
        assert torch.equal(again.images[name].context_feats, f.context_feats)
    prov = det.provenance["context"]
    assert prov["mode"] == "detector" and prov["detector_iou"] == 0.85 and prov["detector_miss_rate"] == 0.03
    assert 0.75 < prov["measured_mean_iou"] < 0.95 and 0.0 <= prov["measured_miss_rate"] < 0.2
    assert prov["objects"] == 52 and prov["detections"] == sum(f.context_feats.shape[0] for f in det.images.values())


def test_user_image_context_is_ordered_by_the_same_rule_and_includes_the_target(stores):
    root, scenes, det, _ = stores
    scene = scenes[0]
    boxes = [o.bbox for o in scene.objects]
    cfg = feat_cfg(root)
    backbone = load_backbone(cfg)
    img = Path(scene.image_path)
    shuffled = boxes[1:][::-1]
    q1 = features_for_query(img, boxes[0], "tl", shuffled, backbone, cfg, DataConfig(), with_grid=False)
    q2 = features_for_query(img, boxes[2], "tl", [b for i, b in enumerate(boxes) if i != 2], backbone, cfg,
                            DataConfig(), with_grid=False)
    assert ((q1.region_roles == ROLE_CONTEXT).sum()) == len(boxes)                   # the target joined them
    assert torch.allclose(q1.region_feats[0, 2:], q2.region_feats[0, 2:], atol=1e-5)  # whichever the target
    assert torch.equal(q1.region_boxes[0, 2:], q2.region_boxes[0, 2:])
    ordered = query_context(boxes[0], shuffled, DataConfig())
    assert ordered == [boxes[i] for i in reading_order(boxes)]
    assert query_context(boxes[0], boxes, DataConfig()) == ordered                   # a copy is not added twice
    # the stored detections, passed as a whole detector output, give the store's context block
    d = simulate_detections(scene.image_file, boxes, W, H, DataConfig())
    q3 = features_for_query(img, boxes[1], scene.objects[1].dest_box, d.boxes, backbone, cfg, DataConfig(),
                            with_grid=False, context_includes_target=True)
    ref = det.batch([Sample(scene.image_file, 1, 0)], with_grid=False)
    assert torch.allclose(q3.region_feats, ref.region_feats, atol=1e-4)
    assert torch.allclose(q3.region_boxes, ref.region_boxes, atol=1e-6)


def test_bad_context_settings_name_the_field():
    boxes = random_boxes(random.Random(3), 3)
    with pytest.raises(ValueError, match="data.context"):
        query_context(boxes[0], boxes[1:], DataConfig(context="nearest"))
    with pytest.raises(ValueError, match="data.detector_iou"):
        simulate_detections("a.png", boxes, W, H, DataConfig(detector_iou=0.0))
    with pytest.raises(ValueError, match="data.detector_miss_rate"):
        simulate_detections("a.png", boxes, W, H, DataConfig(detector_miss_rate=1.0))


def test_viz_sample_crops_follow_the_context_mode(stores):
    from crt_core.data.bins import quadrant_bins
    from crt_core.features import load_image
    from crt_core.report.figures.viz import sample_crops

    _, scenes, det, _ = stores
    scene = scenes[0]
    img, bins = load_image(scene.image_path), quadrant_bins(0.0, 0.0, W, H)
    old = sample_crops(img, scene, 0, bins, 0.1, 16, 30)
    new = sample_crops(img, scene, 0, bins, 0.1, 16, 30, data_cfg=DataConfig())
    assert len(old) == 2 + len(scene.objects) - 1
    assert len(new) == 2 + det.images[scene.image_file].context_feats.shape[0]


@pytest.mark.parametrize("method,streams", [("ort", ("context",)), ("crt", ("context",)),
                                            ("crt", ("context", "destination", "target"))])
def test_ort_and_ablation_a_outputs_do_not_depend_on_the_target(stores, method, streams):
    from crt_core.config import ModelConfig
    from crt_core.models import build_model

    _, scenes, det, _ = stores
    scene = scenes[0]
    torch.manual_seed(0)
    model = build_model(ModelConfig(method=method, streams=streams, feat_dim=det.feat_dim, d_model=16, n_heads=2,
                                    n_enc_layers=1, n_dec_layers=1, d_ff=32, dropout=0.0, vocab_size=12)).eval()
    samples = [Sample(scene.image_file, i, 0) for i in range(len(scene.objects))]
    batch = det.batch(samples, with_grid=False)
    tokens = torch.tensor([[1, 5, 6, 7]]).repeat(len(samples), 1)
    with torch.no_grad():
        logits = model(batch, tokens).logits                                     # (n, T, V)
    same = torch.allclose(logits, logits[:1].expand_as(logits), atol=1e-5)
    assert same == (streams == ("context",))                  # blind to the target only without its stream


def test_a_run_saved_before_detector_context_loads_as_annotated_nearest() -> None:
    from crt_core.config import get_profile
    from crt_core.training import profile_from_dict

    saved = get_profile("smoke").to_dict()
    saved["data"].pop("context")
    assert profile_from_dict(saved).data.context == "annotated_nearest"
    assert profile_from_dict(get_profile("smoke").to_dict()).data.context == "detector"
