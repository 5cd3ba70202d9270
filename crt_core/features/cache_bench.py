"""``crt bench``'s feature-cache benchmark: extraction against a cache hit on a small synthetic folder, measured
side by side in one run.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from ..config import DataConfig, FeatureConfig
from ..data.records import DEST_CODES, BBox, Scene
from .backbones import clear_hash_memo
from .cache import IMAGE_DIR, load_or_build_features
# ----------------------------------------------------------------------------------------------- benchmark

def make_synthetic_scenes(folder: str | Path, n_images: int = 4, n_objects: int = 8, width: int = 320,
                          height: int = 252, seed: int = 0) -> list[Scene]:
    """Tiny scenes of coloured rectangles on a dark floor, written as PNGs under ``folder/image_file`` (for the
    benchmark and the tests; the real synthetic generator lives in ``crt_core.data``)."""
    import random

    from PIL import Image, ImageDraw

    from ..data.records import SceneObject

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
