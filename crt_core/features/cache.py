"""The feature store of one dataset split, and its cache on disk.

A :class:`FeatureStore` keeps, per image: the pooled object features (n_obj, D), the four bin features (4, D) in
``DEST_CODES`` order, their normalised boxes, the whole-image grid (Hg, Wg, D) in float16 and, in
``DataConfig.context = "detector"`` mode, the pooled crops of the simulated detections (n_det, D) with their boxes
(:mod:`crt_core.features.detector`; jittered boxes are other crops than the annotated ones: at most n_obj extra
crops per image, every detection, uncapped, so that ``max_context`` stays out of the key). ``batch(samples)``
assembles :class:`~crt_core.models.base.FeatureBatch` es from it.

**Cache key** (``FeatureConfig.cache_dir``): the sha256 of a canonical JSON of everything the stored tensors
depend on, and nothing else:

- the dataset content: per image (sorted by file name) its file name, the **sha256 of the image file's bytes**
  and every object box; plus the sha256 of the dataset's ``bins.json`` (or "quadrants" when absent);
- the backbone name and the **sha256 of its weights file** ("random-seed0" for random weights);
- the crop settings: ``crop_margin``, ``crop_size``, ``grid_size``, and whether grids are stored;
- in detector mode only: the detector settings (mean IoU, miss rate, seed, simulation version) and the sha256 of
  every image's detection boxes (so an ``annotated_nearest`` store keeps the key it had before detector mode);
- the cache format version.

We hash the scenes' boxes rather than the jsonl bytes, so editing instructions or destinations (which are read
from the scenes, never from the cache) does not recompute features, while any change to an image's pixels, a box,
the bins, the weights or a crop setting does. Hashing the images costs one read of each file on every load
(about 1 s per GB).

**File format**: ``CRTFEAT1\\n`` + the payload's sha256 (64 hex) + ``\\n`` + the payload (``torch.save`` of plain
dicts, lists and tensors; loaded with ``weights_only=True``). Writes go to a temp file in the same folder and
``os.replace`` it, so a reader never sees a partial file. A file whose magic, checksum, payload or key does not
check out is rebuilt with a warning. A JSON manifest beside it says what the key covers.
"""
from __future__ import annotations

import hashlib
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import torch
from PIL import Image
from torch import Tensor
from tqdm.auto import tqdm

from crt_core.config import DataConfig, FeatureConfig
from crt_core.data.bins import BINS_FILE, load_bin_layout
from crt_core.data.records import DEST_CODES, BBox, Sample, Scene
from crt_core.features.allocator import pad_heap_top
from crt_core.features.backbones import Backbone, describe_weights, extract_grid, extract_pooled, load_backbone
from crt_core.features.cache_file import (CACHE_FORMAT, CACHE_SUFFIX, HEADER_BYTES, MAGIC,  # noqa: F401 (re-exported)
                                          FeatureCacheError, read_payload, save_store)
from crt_core.features.detector import (Detections, check_context_config, context_provenance, detection_stats,
                                        simulate_detections)
from crt_core.features.regions import (assemble_regions, context_order, crop_region, load_image, margin_box,
                                       normalised_box, resize_whole, source_bin_index, stack_batch)
from crt_core.models.base import FeatureBatch
from crt_core.paths import resolve, sha256_file
from crt_core.stage_timing import FEATURE_CACHE, FEATURE_EXTRACTION, stage

IMAGE_DIR = "image_file"   # PFN-PIC keeps its images in dataset/image_file/


@dataclass
class ImageFeatures:
    """The stored features of one image."""

    width: int
    height: int
    object_feats: Tensor        # (n_obj, D) float32 pooled crops
    object_boxes: Tensor        # (n_obj, 4) normalised xyxy
    bin_feats: Tensor           # (4, D) float32, DEST_CODES order
    bin_boxes: Tensor           # (4, 4) normalised xyxy
    grid: Tensor | None = None  # (Hg, Wg, D) float16
    context_feats: Tensor | None = None   # (n_det, D) float32 detector-mode crops, reading order
    context_boxes: Tensor | None = None   # (n_det, 4) normalised xyxy of the detections
    context_source: Tensor | None = None  # (n_det,) long, the annotated object each detection comes from

    _OPTIONAL = ("grid", "context_feats", "context_boxes", "context_source")

    def to_payload(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height, "object_feats": self.object_feats,
                "object_boxes": self.object_boxes, "bin_feats": self.bin_feats, "bin_boxes": self.bin_boxes,
                **{k: getattr(self, k) for k in self._OPTIONAL}}

    @classmethod
    def from_payload(cls, d: dict[str, Any]) -> "ImageFeatures":
        required = {k: d[k] for k in ("width", "height", "object_feats", "object_boxes", "bin_feats", "bin_boxes")}
        return cls(**required, **{k: d.get(k) for k in cls._OPTIONAL})


def _where(scene: Scene) -> str:
    src = scene.source or "<scenes>"
    return f"{src}: line {scene.line}" if scene.line is not None else src


def image_path_of(scene: Scene, data_dir: str | Path) -> Path:
    """``scene.image_path`` when the reader set it, else ``data_dir/image_file/<name>`` (the PFN-PIC layout),
    else ``data_dir/<name>``. Raises FileNotFoundError naming the jsonl file, line and field."""
    candidates = [Path(scene.image_path)] if scene.image_path else []
    candidates += [Path(data_dir) / IMAGE_DIR / scene.image_file, Path(data_dir) / scene.image_file]
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(f"{_where(scene)}: field 'image_file': image {scene.image_file!r} not found "
                            f"(looked at {', '.join(str(c) for c in candidates)})")


class FeatureStore:
    """Per-image features of one split, plus what ``batch`` needs from the scenes (boxes for the context order,
    destinations). Tensors live on the CPU; move batches with ``FeatureBatch.to``.

    ``context``: ``"annotated_nearest"`` (context = other annotated objects, nearest first) or ``"detector"``
    (context = the image's stored detections, the same for every target; needs ``context_feats``)."""

    def __init__(self, images: dict[str, ImageFeatures], scenes: Sequence[Scene], max_context: int,
                 provenance: dict[str, Any], context: str = "annotated_nearest") -> None:
        self.images = images
        self.max_context = max_context
        self.context = context
        self.num_regions = max_context + 2
        self.provenance = provenance
        self.scenes = {s.image_file: s for s in scenes}
        self._context: dict[tuple[str, int], list[int]] = {}
        for name, scene in self.scenes.items():
            if name not in images:
                raise KeyError(f"{_where(scene)}: image {name!r} has no features in the store")
            n = images[name].object_feats.shape[0]
            if n != len(scene.objects):
                raise ValueError(f"{_where(scene)}: image {name!r} has {len(scene.objects)} objects but "
                                 f"{n} stored features")
            if context == "detector" and images[name].context_feats is None:
                raise ValueError(f"{_where(scene)}: image {name!r} has no detector context features "
                                 f"(the store was built for context='annotated_nearest')")
        if context not in ("detector", "annotated_nearest"):
            raise ValueError(f"data.context: {context!r} is not one of ('detector', 'annotated_nearest')")

    @property
    def feat_dim(self) -> int:
        return int(self.provenance["feat_dim"])

    @property
    def has_grid(self) -> bool:
        return all(f.grid is not None for f in self.images.values())

    def __len__(self) -> int:
        return len(self.images)

    def __contains__(self, image_file: str) -> bool:
        return image_file in self.images

    def context_of(self, image_file: str, object_index: int) -> list[int]:
        """The context rows of a target, at most ``max_context``: object indices, nearest first
        (``"annotated_nearest"``), or detection indices in reading order, whatever the target (``"detector"``)."""
        if self.context == "detector":
            return list(range(min(self.max_context, self.images[image_file].context_feats.shape[0])))
        key = (image_file, object_index)
        if key not in self._context:
            boxes = [o.bbox for o in self.scenes[image_file].objects]
            self._context[key] = context_order(object_index, boxes, self.max_context)
        return self._context[key]

    def context_regions(self, image_file: str, object_index: int) -> tuple[Tensor, Tensor]:
        """The context block of a target: feats (C, D), normalised boxes (C, 4), C <= ``max_context``."""
        f = self.images[image_file]
        ctx = torch.tensor(self.context_of(image_file, object_index), dtype=torch.long)
        if self.context == "detector":
            return f.context_feats[ctx], f.context_boxes[ctx]
        return f.object_feats[ctx], f.object_boxes[ctx]

    def _lookup(self, sample: Sample) -> tuple[Scene, ImageFeatures]:
        scene = self.scenes.get(sample.image_file)
        if scene is None:
            raise KeyError(f"sample {sample}: image {sample.image_file!r} is not in this feature store")
        if not 0 <= sample.object_index < len(scene.objects):
            raise IndexError(f"sample {sample}: object_index {sample.object_index} out of range "
                             f"({len(scene.objects)} objects in {sample.image_file!r})")
        return scene, self.images[sample.image_file]

    def sample_regions(self, sample: Sample) -> tuple[Tensor, Tensor, Tensor]:
        """One sample's (feats (R, D), boxes (R, 4), roles (R,)) in CRB order [targ, dest, cont...]."""
        scene, _ = self._lookup(sample)
        return self.object_regions(sample.image_file, sample.object_index, scene.objects[sample.object_index].dest_box)

    def object_regions(self, image_file: str, object_index: int, dest: str) -> tuple[Tensor, Tensor, Tensor]:
        """The regions of object ``object_index`` as the target, moved to bin ``dest`` (its own or another's: a
        speaker used as a listener asks how every object would be described with the query's destination)."""
        scene, f = self._lookup(Sample(image_file, object_index, 0))
        if dest not in DEST_CODES:
            raise ValueError(f"{_where(scene)}: field 'objects[{object_index}].dest_box': {dest!r} is not one of "
                             f"{DEST_CODES}")
        d = DEST_CODES.index(dest)
        ctx_feats, ctx_boxes = self.context_regions(image_file, object_index)
        return assemble_regions(f.object_feats[object_index], f.object_boxes[object_index], f.bin_feats[d],
                                f.bin_boxes[d], ctx_feats, ctx_boxes, self.num_regions)

    def batch(self, samples: Sequence[Sample], with_grid: bool | None = None) -> FeatureBatch:
        """Samples → FeatureBatch: region_feats (B, R, D), region_boxes (B, R, 4), region_roles (B, R),
        grid (B, Hg, Wg, D) float32 (when stored; ``with_grid=False`` skips it), target_feat (B, D),
        target_box (B, 4)."""
        use_grid = self.has_grid if with_grid is None else with_grid
        if use_grid and not self.has_grid:
            raise ValueError("this feature store was built without grid features (with_grid=False)")
        rows = [self.sample_regions(s) for s in samples]
        grids = [self.images[s.image_file].grid for s in samples] if use_grid else None
        return self.with_source_bins(stack_batch(rows, grids), [(s.image_file, s.object_index) for s in samples])

    def with_source_bins(self, batch: FeatureBatch, targets: Sequence[tuple[str, int]]) -> FeatureBatch:
        """``batch`` with the crop and box of the bin holding each (image, object) target
        (``source_bin_feat`` (B, D), ``source_bin_box`` (B, 4); :func:`source_bin_index`)."""
        picks = []
        for image_file, i in targets:
            f = self.images[image_file]
            picks.append(source_bin_index(f.object_boxes[i], f.bin_boxes))
        batch.source_bin_feat = torch.stack([self.images[t[0]].bin_feats[k] for t, k in zip(targets, picks)])
        batch.source_bin_box = torch.stack([self.images[t[0]].bin_boxes[k] for t, k in zip(targets, picks)])
        return batch

    def to_payload(self, key: str) -> dict[str, Any]:
        return {"format": CACHE_FORMAT, "key": key, "provenance": self.provenance,
                "images": {name: f.to_payload() for name, f in self.images.items()}}


# ----------------------------------------------------------------------------------------------- building

def extract_image_features(image: Tensor, boxes: Sequence[BBox], bins: dict[str, BBox], backbone: Backbone,
                           feat_cfg: FeatureConfig, with_grid: bool = True,
                           detections: Detections | None = None) -> ImageFeatures:
    """All features of one image (3, H, W): its object boxes, its four bins, the grid and, when given, the
    detections' boxes (one backbone pass over all the crops)."""
    _, h, w = image.shape
    det_boxes = [] if detections is None else list(detections.boxes)
    regions = [*boxes, *(bins[c] for c in DEST_CODES), *det_boxes]
    crops = (crop_region(image, b, feat_cfg.crop_margin, feat_cfg.crop_size) for b in regions)
    feats = extract_pooled(backbone, crops, total=len(regions), batch_size=feat_cfg.batch_size,
                           progress=False)                     # (n + 4, D)
    norm = torch.tensor([normalised_box(b, w, h) for b in regions], dtype=torch.float32).view(-1, 4)
    grid = None
    if with_grid:
        grid = extract_grid(backbone, [resize_whole(image, feat_cfg.grid_size)], total=1, progress=False)[0]
    n, nb = len(boxes), len(boxes) + len(DEST_CODES)
    ctx = {}
    if detections is not None:
        ctx = {"context_feats": feats[nb:].contiguous(), "context_boxes": norm[nb:].clone(),
               "context_source": torch.tensor(detections.source, dtype=torch.long)}
    return ImageFeatures(width=w, height=h, object_feats=feats[:n].contiguous(), object_boxes=norm[:n].clone(),
                         bin_feats=feats[n:nb].contiguous(), bin_boxes=norm[n:nb].clone(), grid=grid, **ctx)


def _check_unique(scenes: Sequence[Scene]) -> None:
    seen: dict[str, Scene] = {}
    for s in scenes:
        if s.image_file in seen:
            raise ValueError(f"{_where(s)}: field 'image_file': {s.image_file!r} appears twice "
                             f"(first at {_where(seen[s.image_file])})")
        seen[s.image_file] = s


def image_size_of(scene: Scene, data_dir: str | Path) -> tuple[int, int]:
    """(width, height) of a scene's image, read from the file header only."""
    path = image_path_of(scene, data_dir)
    try:
        with Image.open(path) as im:
            return im.size
    except (OSError, ValueError) as err:
        raise ValueError(f"{_where(scene)}: field 'image_file': cannot read {path} ({err})") from None


def scene_detections(scenes: Sequence[Scene], data_dir: str | Path,
                     data_cfg: DataConfig) -> dict[str, Detections] | None:
    """The simulated detections of every scene in ``"detector"`` mode, else None."""
    check_context_config(data_cfg)
    if data_cfg.context != "detector":
        return None
    out = {}
    for scene in scenes:
        w, h = image_size_of(scene, data_dir)
        out[scene.image_file] = simulate_detections(scene.image_file, [o.bbox for o in scene.objects], w, h, data_cfg)
    return out


def _context_record(scenes: Sequence[Scene], data_cfg: DataConfig,
                    detections: dict[str, Detections] | None) -> dict[str, Any]:
    if detections is None:
        return context_provenance(data_cfg)
    stats = detection_stats([detections[s.image_file] for s in scenes],
                            [[o.bbox for o in s.objects] for s in scenes], data_cfg.max_context)
    return context_provenance(data_cfg, stats)


@stage(FEATURE_EXTRACTION)
def build_feature_store(scenes: Sequence[Scene], data_dir: str | Path, feat_cfg: FeatureConfig,
                        data_cfg: DataConfig, backbone: Backbone | None = None, device: str = "cpu",
                        with_grid: bool = True, progress: bool = True,
                        detections: dict[str, Detections] | None = None) -> FeatureStore:
    """Extract every image's features (no cache). ``detections``: :func:`scene_detections`, computed here when
    not given."""
    _check_unique(scenes)
    pad_heap_top()                       # the batches' activations stay in the heap (crt_core.features.allocator)
    if detections is None:
        detections = scene_detections(scenes, data_dir, data_cfg)
    if backbone is None:
        backbone = load_backbone(feat_cfg, device=device)
    images: dict[str, ImageFeatures] = {}
    n_crops = sum(len(s.objects) + len(DEST_CODES) for s in scenes)
    if detections is not None:
        n_crops += sum(len(d.boxes) for d in detections.values())
    with tqdm(total=n_crops, desc=f"features ({backbone.spec.name})", unit="crop", disable=not progress) as bar:
        for scene in scenes:
            img = load_image(image_path_of(scene, data_dir))    # (3, H, W)
            _, h, w = img.shape
            boxes = [o.bbox for o in scene.objects]
            for i, b in enumerate(boxes):
                try:
                    margin_box(b, feat_cfg.crop_margin, w, h)
                except ValueError as err:
                    raise ValueError(f"{_where(scene)}: field 'objects[{i}].bbox': {err}") from None
            bins = load_bin_layout(data_dir, w, h)
            det = None if detections is None else detections[scene.image_file]
            feats = extract_image_features(img, boxes, bins, backbone, feat_cfg, with_grid, det)
            if not all(t is None or torch.isfinite(t).all()
                       for t in (feats.object_feats, feats.bin_feats, feats.grid, feats.context_feats)):
                raise ValueError(f"{_where(scene)}: field 'image_file': non-finite features for {scene.image_file!r}")
            images[scene.image_file] = feats
            bar.update(len(boxes) + len(DEST_CODES) + (0 if det is None else len(det.boxes)))
    provenance = dict(backbone.provenance)
    provenance.update(crop_margin=feat_cfg.crop_margin, crop_size=feat_cfg.crop_size,
                      grid_size=list(feat_cfg.grid_size), with_grid=with_grid,
                      precision="bf16 autocast, channels_last" if feat_cfg.bf16 else "fp32",
                      context=_context_record(scenes, data_cfg, detections))
    return FeatureStore(images, scenes, data_cfg.max_context, provenance, context=data_cfg.context)


# ----------------------------------------------------------------------------------------------- the cache

def cache_key_fields(scenes: Sequence[Scene], data_dir: str | Path, feat_cfg: FeatureConfig,
                     weights: dict[str, Any], with_grid: bool = True,
                     detections: dict[str, Detections] | None = None,
                     data_cfg: DataConfig | None = None) -> dict[str, Any]:
    """What the cache key covers (see the module docstring); JSON-serialisable. ``detections`` (detector mode,
    with its ``data_cfg``) adds the detector settings and the detection boxes."""
    bins_file = Path(data_dir) / BINS_FILE
    dataset = []
    for scene in sorted(scenes, key=lambda s: s.image_file):
        dataset.append({"image_file": scene.image_file,
                        "image_sha256": sha256_file(image_path_of(scene, data_dir)),
                        "boxes": [[o.bbox.x, o.bbox.y, o.bbox.width, o.bbox.height] for o in scene.objects]})
    dataset_sha = hashlib.sha256(json.dumps(dataset, sort_keys=True).encode()).hexdigest()
    extra: dict[str, Any] = {}
    if detections is not None:
        if data_cfg is None:
            raise ValueError("cache_key_fields: detections need their data_cfg")
        det = [[s.image_file, [[b.x, b.y, b.width, b.height] for b in detections[s.image_file].boxes]]
               for s in sorted(scenes, key=lambda s: s.image_file)]
        prov = context_provenance(data_cfg)
        extra["context"] = {"mode": "detector", "detector_iou": float(data_cfg.detector_iou),
                            "detector_miss_rate": float(data_cfg.detector_miss_rate),
                            "detector_seed": int(data_cfg.detector_seed),
                            "detector_version": prov["detector_version"],
                            "detections_sha256": hashlib.sha256(json.dumps(det).encode()).hexdigest()}
    return {**extra, "format": CACHE_FORMAT,
            "backbone": weights["backbone"],
            "weights_sha256": weights["weights_sha256"] or f"random-seed{weights['random_seed']}",
            "crop_margin": float(feat_cfg.crop_margin), "crop_size": int(feat_cfg.crop_size),
            "grid_size": [int(v) for v in feat_cfg.grid_size], "with_grid": bool(with_grid),
            "bins": sha256_file(bins_file) if bins_file.is_file() else "quadrants",
            "n_images": len(dataset), "dataset_sha256": dataset_sha,
            **({"bf16": True} if feat_cfg.bf16 else {})}    # absent when off: fp32 caches keep their keys


def cache_key(fields: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()


def cache_path(feat_cfg: FeatureConfig, key: str, name: str = "features") -> Path:
    return resolve(feat_cfg.cache_dir) / f"{name}-{feat_cfg.backbone}-{key[:20]}{CACHE_SUFFIX}"


@stage(FEATURE_CACHE)
def load_or_build_features(scenes: Sequence[Scene], data_dir: str | Path, feat_cfg: FeatureConfig,
                           data_cfg: DataConfig, device: str = "cpu", name: str = "features",
                           with_grid: bool = True, progress: bool = True) -> FeatureStore:
    """The split's FeatureStore: loaded from the cache when the key matches, else extracted and cached.

    A corrupt cache file is rebuilt with a warning. ``store.provenance`` records the backbone and weights, the
    crop settings, the cache file and whether this was a hit.
    """
    _check_unique(scenes)
    detections = scene_detections(scenes, data_dir, data_cfg)
    weights = describe_weights(feat_cfg)
    fields = cache_key_fields(scenes, data_dir, feat_cfg, weights, with_grid, detections, data_cfg)
    key = cache_key(fields)
    path = cache_path(feat_cfg, key, name)
    if path.is_file():
        try:
            obj = read_payload(path, key)
            images = {k: ImageFeatures.from_payload(v) for k, v in obj["images"].items()}
            store = FeatureStore(images, scenes, data_cfg.max_context, dict(obj["provenance"]),
                                 context=data_cfg.context)
            store.provenance.update(cache_file=str(path), cache_key=key, cache_hit=True,
                                    context=_context_record(scenes, data_cfg, detections))
            return store
        except (FeatureCacheError, KeyError, TypeError, ValueError) as err:
            warnings.warn(f"feature cache {path} is unusable ({err}); rebuilding it", stacklevel=2)
    backbone = load_backbone(feat_cfg, device=device, provenance=weights)
    store = build_feature_store(scenes, data_dir, feat_cfg, data_cfg, backbone=backbone, with_grid=with_grid,
                                progress=progress, detections=detections)
    save_store(store, path, key, fields)
    store.provenance.update(cache_file=str(path), cache_key=key, cache_hit=False)
    return store
