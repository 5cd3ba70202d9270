"""``crt bench``'s feature-cache benchmark: extraction against a cache hit on a small synthetic folder, measured
side by side in one run.
"""
from __future__ import annotations

import random
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from PIL import Image, ImageDraw

from crt_core.bench.timing import interleaved_times
from crt_core.config import DataConfig, FeatureConfig
from crt_core.data.records import DEST_CODES, BBox, Scene, SceneObject
from crt_core.features.backbones import extract_pooled, load_backbone
from crt_core.features.cache import IMAGE_DIR, load_or_build_features
from crt_core.paths import clear_hash_memo
from crt_core.training.precision import cpu_bf16_support

# ----------------------------------------------------------------------------------------------- benchmark

def make_synthetic_scenes(folder: str | Path, n_images: int = 4, n_objects: int = 8, width: int = 320,
                          height: int = 252, seed: int = 0) -> list[Scene]:
    """Tiny scenes of coloured rectangles on a dark floor, written as PNGs under ``folder/image_file`` (for the
    benchmark and the tests; the real synthetic generator lives in ``crt_core.data``)."""


    rng = random.Random(seed)
    img_dir = Path(folder) / IMAGE_DIR
    img_dir.mkdir(parents=True, exist_ok=True)
    scenes = []
    for k in range(n_images):
        im = Image.new("RGB", (width, height), (30, 30, 34))
        draw = ImageDraw.Draw(im)
        objects = []
        for i in range(n_objects):
            bw, bh = rng.uniform(0.08, 0.2) * width, rng.uniform(0.08, 0.2) * height
            x, y = rng.uniform(0, width - bw), rng.uniform(0, height - bh)
            colour = tuple(rng.randrange(40, 256) for _ in range(3))
            draw.rectangle([x, y, x + bw, y + bh], fill=colour)
            objects.append(SceneObject(BBox(x, y, bw, bh), rng.choice(DEST_CODES), [f"move object {i}"]))
        name = f"{k + 1}.png"
        im.save(img_dir / name)
        scenes.append(Scene(image_file=name, objects=objects, image_path=str(img_dir / name)))
    return scenes


def bench_feature_cache(n_images: int = 8, n_objects: int = 12, crop_size: int = 96,
                        grid_size: tuple[int, int] = (160, 128), backbone: str = "efficientnet_lite0",
                        folder: str | Path | None = None) -> dict[str, float]:
    """Time a feature extraction (cache miss, written) against a cache hit on the same small synthetic set.

    Returns {"extract_s", "hit_s", "speedup", "n_images", "n_crops"}; both timings include the cache-key
    computation (hashing every image and the weights). ``n_crops`` counts the detector-mode context crops of the
    default ``DataConfig`` too.
    """
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        scenes = make_synthetic_scenes(tmp, n_images=n_images, n_objects=n_objects)
        feat_cfg = FeatureConfig(backbone=backbone, crop_size=crop_size, grid_size=grid_size,
                                 cache_dir=str(Path(tmp) / "cache"))
        data_cfg = DataConfig()
        t0 = time.perf_counter()
        built = load_or_build_features(scenes, tmp, feat_cfg, data_cfg, progress=False)
        t1 = time.perf_counter()
        clear_hash_memo()   # a fair hit: re-hash the weights and images as a fresh process would
        hit = load_or_build_features(scenes, tmp, feat_cfg, data_cfg, progress=False)
        t2 = time.perf_counter()
        if built.provenance["cache_hit"] or not hit.provenance["cache_hit"]:
            raise RuntimeError("bench_feature_cache: expected a miss then a hit")
        n_crops = sum(f.object_feats.shape[0] + f.bin_feats.shape[0]
                      + (0 if f.context_feats is None else f.context_feats.shape[0]) for f in built.images.values())
    extract_s, hit_s = t1 - t0, t2 - t1
    return {"extract_s": extract_s, "hit_s": hit_s, "speedup": extract_s / max(hit_s, 1e-9),
            "n_images": float(n_images), "n_crops": float(n_crops)}


def bench_backbone_bf16(backbone: str = "resnet50", n_crops: int = 16, size: int = 224, repeats: int = 2
                        ) -> dict[str, Any]:
    """Feature extraction in float32 against ``FeatureConfig.bf16`` (bf16 autocast, channels_last), measured
    side by side in one run on the same random-weight backbone and crops: crops/s of each, the speedup and how
    close the bf16 features are (mean cosine similarity and the largest relative L2 difference per crop)."""


    torch.manual_seed(0)
    crops = torch.rand(n_crops, 3, size, size)
    nets = {name: load_backbone(FeatureConfig(backbone=backbone, weights="random", allow_random_weights=True,
                                              bf16=name == "bf16")) for name in ("fp32", "bf16")}
    run = {name: (lambda net=net: extract_pooled(net, iter(crops), batch_size=n_crops, progress=False))
           for name, net in nets.items()}
    times = interleaved_times(run, repeats=repeats, warmup=1)
    a, b = run["fp32"](), run["bf16"]()
    cos = torch.nn.functional.cosine_similarity(a, b, dim=1)
    rel = (a - b).norm(dim=1) / a.norm(dim=1).clamp_min(1e-12)
    native, why = cpu_bf16_support()
    return {"backbone": f"{backbone} (random weights)", "crops": n_crops, "size": size,
            "threads": torch.get_num_threads(), "bf16_native": native, "bf16_support": why,
            "fp32_crops_per_s": n_crops / times["fp32"], "bf16_crops_per_s": n_crops / times["bf16"],
            "speedup": times["fp32"] / times["bf16"], "mean_cosine": float(cos.mean()),
            "max_relative_l2": float(rel.max())}
