"""Region crops, context order, batch assembly and the on-disk feature cache. Tiny images, crop_size 64."""
from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import pytest
import torch
from PIL import Image, ImageDraw

from crt_core.config import DataConfig, FeatureConfig
from crt_core.data.records import DEST_CODES, BBox, Sample, Scene, SceneObject
from crt_core.bench.feature_cache import bench_feature_cache
from crt_core.features import (cache_path, context_order, crop_region, features_for_query,
                               load_backbone, load_or_build_features, margin_box, read_payload)
from crt_core.features.cache import FeatureCacheError, cache_key, cache_key_fields
from crt_core.features.regions import load_image
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET

W, H = 160, 120
GRID = (96, 64)     # (W, H) → a 2 x 3 grid with stride 32


def feat_cfg(tmp_path: Path, **kw) -> FeatureConfig:
    base = dict(crop_size=64, grid_size=GRID, batch_size=16, cache_dir=str(tmp_path / "cache"))
    base.update(kw)
    return FeatureConfig(**base)


BOXES = [BBox(10, 10, 30, 20), BBox(50, 15, 20, 20), BBox(100, 60, 40, 30), BBox(20, 70, 25, 35),
         BBox(120, 10, 20, 40)]


def write_scenes(root: Path, n_images: int = 2, boxes: list[BBox] = BOXES) -> list[Scene]:
    """Scenes drawn with PIL under root/image_file, as a reader would return them (source, line set)."""
    img_dir = root / "image_file"
    img_dir.mkdir(parents=True, exist_ok=True)
    scenes = []
    for k in range(n_images):
        im = Image.new("RGB", (W, H), (20, 20, 25))
        draw = ImageDraw.Draw(im)
        objects = []
        for i, b in enumerate(boxes):
            colour = ((60 * i + 40 * k) % 256, (200 - 30 * i) % 256, (90 + 50 * k) % 256)
            draw.rectangle([b.x, b.y, b.x + b.width - 1, b.y + b.height - 1], fill=colour)
            objects.append(SceneObject(b, DEST_CODES[(i + k) % 4], [f"move the thing {i}", f"take thing {i}"]))
        name = f"{k + 1}.png"
        im.save(img_dir / name)
        scenes.append(Scene(image_file=name, objects=objects, source=str(root / "en.train.jsonl"), line=k + 1))
    return scenes


pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ------------------------------------------------------------------------------------------- crop geometry

def test_margin_box_adds_margin_and_clips():
    assert margin_box(BBox(10, 20, 40, 20), 0.1, 100, 100) == (6, 18, 54, 42)
    assert margin_box(BBox(10, 20, 40, 20), 0.0, 100, 100) == (10, 20, 50, 40)
    assert margin_box(BBox(10.4, 20.6, 39.2, 19.0), 0.0, 100, 100) == (10, 20, 50, 40)   # floor / ceil
    assert margin_box(BBox(0, 0, 50, 50), 0.2, 100, 80) == (0, 0, 60, 60)                # clipped top-left
    assert margin_box(BBox(70, 50, 30, 30), 0.5, 100, 80) == (55, 35, 100, 80)           # clipped bottom-right
    assert margin_box(BBox(-10, -5, 30, 20), 0.0, 100, 80) == (0, 0, 20, 15)             # partly outside
    with pytest.raises(ValueError, match="outside"):
        margin_box(BBox(120, 10, 10, 10), 0.1, 100, 80)
    with pytest.raises(ValueError, match="positive"):
        margin_box(BBox(10, 10, 0, 10), 0.1, 100, 80)
    with pytest.raises(ValueError, match="finite"):
        margin_box(BBox(float("nan"), 10, 5, 10), 0.1, 100, 80)


def test_crop_region_takes_the_box():
    img = torch.zeros(3, 80, 100)
    img[0, 20:40, 10:50] = 1.0                                          # a red box at (10, 20, 40, 20)
    crop = crop_region(img, BBox(10, 20, 40, 20), 0.0, 32)
    assert crop.shape == (3, 32, 32)
    assert torch.allclose(crop[0], torch.ones(32, 32), atol=1e-5) and crop[1:].abs().max() < 1e-6
    with_margin = crop_region(img, BBox(10, 20, 40, 20), 0.25, 32)   # 10 px of black left and right
    assert with_margin[0, 16, 0] < 0.1 and with_margin[0, 16, 16] > 0.99
    at_border = crop_region(img, BBox(0, 0, 20, 20), 0.5, 32)        # clipped: no padding appears
    assert at_border.shape == (3, 32, 32)


# ------------------------------------------------------------------------------------------- context order

def test_context_nearest_first_ties_by_index_and_capped():
    boxes = [BBox(0, 0, 10, 10), BBox(50, 0, 10, 10), BBox(20, 0, 10, 10), BBox(0, 20, 10, 10),
             BBox(100, 100, 10, 10), BBox(-20, 0, 10, 10)]
    # centres: (5,5) (55,5) (25,5) (5,25) (105,105) (-15,5) → distances 50, 20, 20, ~141, 20 from box 0
    assert context_order(0, boxes, 30) == [2, 3, 5, 1, 4]
    assert context_order(0, boxes, 2) == [2, 3]
    assert context_order(0, boxes, 0) == []
    assert 4 not in context_order(4, boxes, 30) and len(context_order(4, boxes, 30)) == 5
    with pytest.raises(IndexError):
        context_order(6, boxes, 3)


# ------------------------------------------------------------------------------------------- store and batch

@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    scenes = write_scenes(root)
    cfg = feat_cfg(root)
    store = load_or_build_features(scenes, root, cfg, DataConfig(max_context=3, context="annotated_nearest"),
                                   progress=False)
    return root, scenes, cfg, store


def test_batch_shapes_roles_padding(built):
    root, scenes, cfg, store = built
    assert store.provenance["cache_hit"] is False and store.provenance["backbone"] == "efficientnet_lite0"
    assert store.provenance["pretrained"] and store.provenance["weights_sha256"]
    samples = [Sample("1.png", 0, 0), Sample("2.png", 2, 1), Sample("1.png", 4, 1)]
    b = store.batch(samples)
    R = 3 + 2
    assert b.region_feats.shape == (3, R, 1280) and b.region_boxes.shape == (3, R, 4)
    assert b.region_roles.tolist() == [[ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * 3] * 3
    assert b.grid.shape == (3, 2, 3, 1280) and b.grid.dtype == torch.float32
    assert torch.equal(b.target_feat, b.region_feats[:, 0]) and torch.equal(b.target_box, b.region_boxes[:, 0])
    f1 = store.images["1.png"]
    assert f1.object_feats.shape == (5, 1280) and f1.bin_feats.shape == (4, 1280) and f1.grid.dtype == torch.float16
    # target: object 4 of 1.png, its x_G; destination: the bin of its dest_box; context: nearest first
    x0, y0, x1, y1 = BOXES[4].xyxy
    assert torch.allclose(b.region_boxes[2, 0], torch.tensor([x0 / W, y0 / H, x1 / W, y1 / H]))
    dest = DEST_CODES.index(scenes[0].objects[4].dest_box)
    assert torch.equal(b.region_feats[2, 1], f1.bin_feats[dest])
    order = context_order(4, BOXES, 3)
    assert torch.equal(b.region_feats[2, 2:], f1.object_feats[order])
    assert torch.equal(b.region_boxes[2, 2:], f1.object_boxes[order])
    assert not torch.equal(f1.object_feats[0], store.images["2.png"].object_feats[0])   # colours differ


def test_padding_when_fewer_objects_than_max_context(built):
    root, scenes, cfg, _ = built
    store = load_or_build_features(scenes, root, cfg, DataConfig(max_context=30, context="annotated_nearest"),
                                   progress=False)
    assert store.provenance["cache_hit"] is True                       # max_context is not a feature setting
    b = store.batch([Sample("2.png", 1, 0)])
    assert b.region_feats.shape == (1, 32, 1280)
    roles = b.region_roles[0]
    assert (roles == ROLE_CONTEXT).sum() == 4 and (roles[6:] == ROLE_PAD).all()
    assert b.region_feats[0, 6:].abs().sum() == 0 and b.region_boxes[0, 6:].abs().sum() == 0
    assert store.batch([Sample("2.png", 1, 0)], with_grid=False).grid is None


def test_batch_bad_samples(built):
    _, _, _, store = built
    with pytest.raises(KeyError, match="9.png"):
        store.batch([Sample("9.png", 0, 0)])
    with pytest.raises(IndexError, match="object_index 7"):
        store.batch([Sample("1.png", 7, 0)])


def test_features_for_query_matches_store(built):
    root, scenes, cfg, store = built
    backbone = load_backbone(cfg)
    target, others = BOXES[1], [b for i, b in enumerate(BOXES) if i != 1]
    q = features_for_query(root / "image_file" / "1.png", target, "br", others, backbone, cfg,
                           DataConfig(max_context=3, context="annotated_nearest"), data_dir=root)
    ref = store.batch([Sample("1.png", 1, 0)])
    f1 = store.images["1.png"]
    assert q.region_feats.shape == ref.region_feats.shape and q.region_roles.tolist() == ref.region_roles.tolist()
    assert torch.allclose(q.region_feats[0, 0], ref.region_feats[0, 0], atol=1e-4)
    assert torch.allclose(q.region_feats[0, 1], f1.bin_feats[DEST_CODES.index("br")], atol=1e-4)
    assert torch.allclose(q.region_feats[0, 2:], ref.region_feats[0, 2:], atol=1e-4)
    assert torch.equal(q.region_boxes[0, 0], ref.region_boxes[0, 0])
    assert torch.equal(q.region_boxes[0, 2:], ref.region_boxes[0, 2:])
    assert torch.equal(q.region_boxes[0, 1], f1.bin_boxes[DEST_CODES.index("br")])
    assert torch.allclose(q.grid, ref.grid, atol=1e-2)
    assert q.source_bin_feat is None                                   # only a source-bin model asks for it
    qs = features_for_query(root / "image_file" / "1.png", target, "br", others, backbone, cfg,
                            DataConfig(max_context=3, context="annotated_nearest"), data_dir=root, with_grid=False,
                            with_source_bin=True)
    assert torch.allclose(qs.source_bin_feat, ref.source_bin_feat, atol=1e-4)      # the bin holding the target
    assert torch.equal(qs.source_bin_box, ref.source_bin_box)
    assert torch.allclose(qs.region_feats, q.region_feats, atol=1e-6)             # the regions are unchanged
    with pytest.raises(ValueError, match="dest"):
        features_for_query(load_image(root / "image_file" / "1.png"), target, "up", others, backbone, cfg,
                           DataConfig())


# ------------------------------------------------------------------------------------------- the cache

def test_cache_hit_loads_identical_tensors_and_ignores_instructions(built):
    root, scenes, cfg, store = built
    for s in scenes:
        for o in s.objects:
            o.instructions.append("an extra instruction")               # not a feature input
    again = load_or_build_features(scenes, root, cfg, DataConfig(max_context=3, context="annotated_nearest"),
                                   progress=False)
    assert again.provenance["cache_hit"] is True
    assert again.provenance["cache_file"] == store.provenance["cache_file"]
    for name, f in store.images.items():
        g = again.images[name]
        for field in ("object_feats", "object_boxes", "bin_feats", "bin_boxes", "grid"):
            assert torch.equal(getattr(f, field), getattr(g, field)), field
    samples = [Sample("1.png", 3, 0), Sample("2.png", 0, 1)]
    assert torch.equal(store.batch(samples).region_feats, again.batch(samples).region_feats)


def test_changed_image_or_setting_recomputes(tmp_path):
    scenes = write_scenes(tmp_path, n_images=1, boxes=BOXES[:2])
    data = DataConfig(max_context=3, context="annotated_nearest")
    first = load_or_build_features(scenes, tmp_path, feat_cfg(tmp_path), data, progress=False)
    # one pixel inside object 0 changes: new key, new features for that object
    path = tmp_path / "image_file" / "1.png"
    im = Image.open(path).convert("RGB")
    im.putpixel((20, 20), (255, 255, 255))
    im.save(path)
    changed = load_or_build_features(scenes, tmp_path, feat_cfg(tmp_path), data, progress=False)
    assert changed.provenance["cache_hit"] is False
    assert changed.provenance["cache_key"] != first.provenance["cache_key"]
    assert not torch.equal(changed.images["1.png"].object_feats[0], first.images["1.png"].object_feats[0])
    for kw in ({"crop_margin": 0.2}, {"crop_size": 32}, {"grid_size": (64, 64)}):
        other = load_or_build_features(scenes, tmp_path, feat_cfg(tmp_path, **kw), data, progress=False)
        assert other.provenance["cache_hit"] is False, kw
    moved = write_scenes(tmp_path / "moved", n_images=1, boxes=[BOXES[0], BBox(52, 15, 20, 20)])
    fields_a = cache_key_fields(scenes, tmp_path, feat_cfg(tmp_path), first.provenance)
    fields_b = cache_key_fields(moved, tmp_path / "moved", feat_cfg(tmp_path), first.provenance)
    assert cache_key(fields_a) != cache_key(fields_b)                  # a moved box changes the key
    random_w = dict(first.provenance, weights_sha256=None, random_seed=0)
    assert cache_key(cache_key_fields(scenes, tmp_path, feat_cfg(tmp_path), random_w)) != cache_key(fields_a)


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage"])
def test_corrupt_cache_is_rebuilt_with_warning(tmp_path, damage):
    scenes = write_scenes(tmp_path, n_images=1, boxes=BOXES[:2])
    cfg, data = feat_cfg(tmp_path), DataConfig(max_context=3, context="annotated_nearest")
    first = load_or_build_features(scenes, tmp_path, cfg, data, progress=False)
    path = Path(first.provenance["cache_file"])
    raw = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "flip":
        path.write_bytes(raw[:-10] + bytes([raw[-10] ^ 0xFF]) + raw[-9:])
    else:
        path.write_bytes(b"hello")
    with pytest.raises(FeatureCacheError, match=path.name):
        read_payload(path)
    with pytest.warns(UserWarning, match="rebuilding"):
        rebuilt = load_or_build_features(scenes, tmp_path, cfg, data, progress=False)
    assert rebuilt.provenance["cache_hit"] is False
    assert torch.allclose(rebuilt.images["1.png"].object_feats, first.images["1.png"].object_feats, atol=1e-5)
    assert read_payload(path)["key"] == first.provenance["cache_key"]    # the file is whole again
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_or_build_features(scenes, tmp_path, cfg, data, progress=False).provenance["cache_hit"]


def test_atomic_write_leaves_no_partial_file(tmp_path, monkeypatch):
    scenes = write_scenes(tmp_path, n_images=1, boxes=BOXES[:2])
    cfg, data = feat_cfg(tmp_path), DataConfig(max_context=3, context="annotated_nearest")

    def broken_fsync(fd):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="disk full"):
        load_or_build_features(scenes, tmp_path, cfg, data, progress=False)
    cache_dir = tmp_path / "cache"
    assert list(cache_dir.iterdir()) == []                              # neither the file nor a temp file
    monkeypatch.undo()
    good = load_or_build_features(scenes, tmp_path, cfg, data, progress=False)
    path = Path(good.provenance["cache_file"])
    before = path.read_bytes()
    monkeypatch.setattr(os, "fsync", broken_fsync)
    from crt_core.features.cache import save_store

    with pytest.raises(OSError):
        save_store(good, path, good.provenance["cache_key"])
    assert path.read_bytes() == before                                  # the old file is untouched
    assert sorted(p.suffix for p in cache_dir.iterdir()) == [".crtfeat", ".json"]
    assert path == cache_path(cfg, good.provenance["cache_key"])


# ------------------------------------------------------------------------------------------- bad input

def test_missing_image_and_bad_box_name_file_line_field(tmp_path):
    scenes = write_scenes(tmp_path, n_images=2, boxes=BOXES[:2])
    (tmp_path / "image_file" / "2.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"en\.train\.jsonl: line 2: field 'image_file'"):
        load_or_build_features(scenes, tmp_path, feat_cfg(tmp_path), DataConfig(), progress=False)
    bad = write_scenes(tmp_path / "bad", n_images=1, boxes=[BOXES[0], BBox(W + 5, 10, 10, 10)])
    with pytest.raises(ValueError, match=r"line 1: field 'objects\[1\]\.bbox'.*outside"):
        load_or_build_features(bad, tmp_path / "bad", feat_cfg(tmp_path), DataConfig(), progress=False)
    dup = write_scenes(tmp_path / "dup", n_images=1, boxes=BOXES[:1])
    with pytest.raises(ValueError, match="appears twice"):
        load_or_build_features(dup + dup, tmp_path / "dup", feat_cfg(tmp_path), DataConfig(), progress=False)


def test_bench_feature_cache_reports_both_timings(tmp_path):
    out = bench_feature_cache(n_images=2, n_objects=3, crop_size=64, grid_size=(64, 64), folder=tmp_path)
    assert set(out) >= {"extract_s", "hit_s", "speedup"}
    assert out["extract_s"] > 0 and out["hit_s"] > 0 and math.isfinite(out["speedup"])
    assert out["speedup"] == pytest.approx(out["extract_s"] / out["hit_s"])
    assert 2 * (3 + 4) < out["n_crops"] <= 2 * (3 + 4 + 3)      # objects, bins and (detector mode) detections


def test_bf16_extraction_is_close_to_fp32_recorded_and_keyed_apart(tmp_path):
    """features.bf16 (autocast + channels_last) gives features within bf16 rounding of float32 ones, says so in
    the provenance and gets its own cache key; a float32 key has no bf16 field (old caches stay valid)."""
    scenes = write_scenes(tmp_path, n_images=1, boxes=BOXES[:3])
    data = DataConfig(max_context=3, context="annotated_nearest")
    fp32 = load_or_build_features(scenes, tmp_path, feat_cfg(tmp_path), data, progress=False)
    bf16 = load_or_build_features(scenes, tmp_path, feat_cfg(tmp_path, bf16=True), data, progress=False)
    assert bf16.provenance["cache_hit"] is False and bf16.provenance["cache_key"] != fp32.provenance["cache_key"]
    assert (fp32.provenance["precision"], bf16.provenance["precision"]) == ("fp32", "bf16 autocast, channels_last")
    a, b = fp32.images["1.png"].object_feats, bf16.images["1.png"].object_feats
    assert b.dtype == torch.float32 and not torch.equal(a, b)
    assert torch.nn.functional.cosine_similarity(a, b, dim=1).min() > 0.99
    assert "bf16" not in cache_key_fields(scenes, tmp_path, feat_cfg(tmp_path), fp32.provenance)
