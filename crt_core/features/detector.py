"""Context regions as a detector sees them (``DataConfig.context = "detector"``, the default).

In the paper the context regions X_cont are what an object detector finds in the whole image: the target is
among them and their order does not depend on which object is the target. We have annotated boxes, not a
detector, so we simulate one, deterministically per (image file, ``DataConfig.detector_seed``), never per target:

- **Misses**: each annotated object is missed with probability ``detector_miss_rate`` (default 0.03).
- **Jitter**: a kept object's box is moved and rescaled as detector output is: centre + σ·(w, h)·n₁,₂ and
  width, height × exp(σ·n₃,₄), n ~ N(0, 1), then clipped to the image. σ is solved (bisection on a fixed
  Monte-Carlo sample, :func:`jitter_sigma`) so that the mean IoU with the true box is ``detector_iou``
  (default 0.85; σ ≈ 0.047). Clipping at the image border only raises the IoU slightly; the measured mean IoU and
  miss rate of a dataset are recorded in the feature store's provenance (:func:`detection_stats`).
- **Order** (:func:`reading_order`): top-to-bottom, then left-to-right, by box centre, simple lexicographic order
  on (centre y, centre x) in pixels, ties by input index. At most ``max_context`` (N = 30) are kept, the first
  ones in that order; the cap is applied when batches are assembled, so it is not a feature setting.

The random draws are made for every object in annotation order whether it is kept or not, so one object's miss
does not change another's jitter. The previous behaviour, the other annotated objects nearest to the target first,
is ``context = "annotated_nearest"`` (:func:`crt_core.features.regions.context_order`).
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np

from crt_core.config import DataConfig
from crt_core.data.records import BBox

CONTEXT_MODES = ("detector", "annotated_nearest")
DETECTOR_VERSION = 1          # bump when the simulation changes: it is part of the feature cache key
ORDER_RULE = "top-to-bottom then left-to-right: lexicographic on (centre y, centre x) in pixels, ties by index"
NEAREST_RULE = "the other annotated objects, nearest centre to the target first, ties by annotation order"
_MIN_SIDE = 1.0               # px: a jittered box never collapses below this after clipping


def check_context_config(cfg: DataConfig) -> None:
    """Raise ValueError naming the field for an unknown mode or an out-of-range rate."""
    if cfg.context not in CONTEXT_MODES:
        raise ValueError(f"data.context: {cfg.context!r} is not one of {CONTEXT_MODES}")
    if not 0.0 < cfg.detector_iou <= 1.0:
        raise ValueError(f"data.detector_iou must be in (0, 1], got {cfg.detector_iou}")
    if not 0.0 <= cfg.detector_miss_rate < 1.0:
        raise ValueError(f"data.detector_miss_rate must be in [0, 1), got {cfg.detector_miss_rate}")
    if cfg.max_context < 0:
        raise ValueError(f"data.max_context must be >= 0, got {cfg.max_context}")


def box_iou(a: BBox, b: BBox) -> float:
    """Intersection over union of two xywh boxes (0 when either is empty)."""
    ax0, ay0, ax1, ay1 = a.xyxy
    bx0, by0, bx1, by1 = b.xyxy
    iw, ih = max(0.0, min(ax1, bx1) - max(ax0, bx0)), max(0.0, min(ay1, by1) - max(ay0, by0))
    inter = iw * ih
    union = a.width * a.height + b.width * b.height - inter
    return inter / union if union > 0 else 0.0


def _iou_of_jitter(n: np.ndarray, sigma: float) -> np.ndarray:
    """Mean-free jitter of the unit box by ``sigma``: n (M, 4) standard normals → IoU (M,) with the unit box."""
    cx, cy = sigma * n[:, 0], sigma * n[:, 1]
    w, h = np.exp(sigma * n[:, 2]), np.exp(sigma * n[:, 3])
    iw = np.clip(np.minimum(0.5, cx + w / 2) - np.maximum(-0.5, cx - w / 2), 0, None)
    ih = np.clip(np.minimum(0.5, cy + h / 2) - np.maximum(-0.5, cy - h / 2), 0, None)
    inter = iw * ih
    return inter / (1.0 + w * h - inter)


@lru_cache(maxsize=32)
def jitter_sigma(mean_iou: float) -> float:
    """σ whose jitter has mean IoU ``mean_iou`` with the true box (before clipping; IoU is scale-free, so this
    holds for every box size). Bisection on 20,000 fixed draws; mean IoU falls monotonically with σ."""
    if mean_iou >= 1.0:
        return 0.0
    n = np.random.default_rng(12345).standard_normal((20000, 4))
    lo, hi = 0.0, 2.0
    for _ in range(50):
        mid = (lo + hi) / 2
        if _iou_of_jitter(n, mid).mean() > mean_iou:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def _image_rng(image_file: str, seed: int) -> np.random.Generator:
    digest = hashlib.sha256(f"crt-detector-v{DETECTOR_VERSION}|{seed}|{image_file}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def reading_order(boxes: Sequence[BBox]) -> list[int]:
    """Indices of ``boxes`` top-to-bottom, then left-to-right (lexicographic on centre (y, x)), ties by index."""
    return sorted(range(len(boxes)), key=lambda i: (boxes[i].center[1], boxes[i].center[0], i))


@dataclass
class Detections:
    """The simulated detector's output for one image, in :func:`reading_order` (all of them, uncapped)."""

    boxes: list[BBox]          # jittered, clipped to the image
    source: list[int]          # the annotated object each detection comes from
    n_objects: int             # annotated objects in the image (for the miss rate)


def simulate_detections(image_file: str, boxes: Sequence[BBox], width: float, height: float,
                        cfg: DataConfig) -> Detections:
    """The detections of one image: misses and jitter drawn from (image_file, ``cfg.detector_seed``) only."""
    check_context_config(cfg)
    rng = _image_rng(image_file, cfg.detector_seed)
    sigma = jitter_sigma(float(cfg.detector_iou))
    draws = rng.random(len(boxes)), rng.standard_normal((len(boxes), 4))   # drawn for every object
    kept: list[BBox] = []
    source: list[int] = []
    for i, box in enumerate(boxes):
        if draws[0][i] < cfg.detector_miss_rate:
            continue
        n = draws[1][i]
        cx, cy = box.center
        w, h = box.width * math.exp(sigma * n[2]), box.height * math.exp(sigma * n[3])
        cx, cy = cx + sigma * box.width * n[0], cy + sigma * box.height * n[1]
        x0, y0 = min(max(0.0, cx - w / 2), width - _MIN_SIDE), min(max(0.0, cy - h / 2), height - _MIN_SIDE)
        x1, y1 = max(min(width, cx + w / 2), x0 + _MIN_SIDE), max(min(height, cy + h / 2), y0 + _MIN_SIDE)
        kept.append(BBox(x0, y0, x1 - x0, y1 - y0))
        source.append(i)
    order = reading_order(kept)
    return Detections(boxes=[kept[k] for k in order], source=[source[k] for k in order], n_objects=len(boxes))


def detection_stats(detections: Sequence[Detections], true_boxes: Sequence[Sequence[BBox]],
                    max_context: int) -> dict[str, float]:
    """Measured mean IoU (detections vs their true boxes), miss rate, counts, and how many images have more
    detections than ``max_context`` (those lose their last ones in reading order)."""
    ious = [box_iou(d, truth[s]) for det, truth in zip(detections, true_boxes) for d, s in zip(det.boxes, det.source)]
    n_obj = sum(d.n_objects for d in detections)
    n_det = sum(len(d.boxes) for d in detections)
    return {"measured_mean_iou": round(float(np.mean(ious)), 4) if ious else float("nan"),
            "measured_miss_rate": round(1.0 - n_det / n_obj, 4) if n_obj else 0.0,
            "detections": n_det, "objects": n_obj,
            "images_over_max_context": sum(len(d.boxes) > max_context for d in detections)}


def context_provenance(cfg: DataConfig, stats: dict[str, float] | None = None) -> dict[str, object]:
    """What the run's context regions were, for the store's (and so every run's) provenance."""
    if cfg.context == "annotated_nearest":
        return {"mode": "annotated_nearest", "order": NEAREST_RULE, "max_context": cfg.max_context}
    out: dict[str, object] = {"mode": "detector", "order": ORDER_RULE, "max_context": cfg.max_context,
                              "includes_target": True, "detector_iou": cfg.detector_iou,
                              "detector_miss_rate": cfg.detector_miss_rate, "detector_seed": cfg.detector_seed,
                              "jitter_sigma": round(jitter_sigma(float(cfg.detector_iou)), 5),
                              "detector_version": DETECTOR_VERSION}
    if stats:
        out.update(stats)
    return out
