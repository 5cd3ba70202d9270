"""Region crops, context selection and the assembly of model inputs into a :class:`FeatureBatch`.

Each region x_i = (x_V, x_G) (docs/design.md §1):

- x_V: the box cropped with a margin (``FeatureConfig.crop_margin`` of the box size on each side, clipped at the
  image border), resized to ``crop_size`` x ``crop_size`` with ``F.interpolate`` (bilinear, antialias; no
  torchvision, no roi_align; the aspect ratio is not kept, as the paper's 224x224 crops), then the backbone's
  last conv stage global-average-pooled into D dims.
- x_G = [xmin/W, ymin/H, xmax/W, ymax/H] of the box clipped to the image (``BBox.normalised``).

The region order is the CRB's [targ, dest, cont_1..cont_N], padded with zeros (role ``ROLE_PAD``) to
R = max_context + 2. The target and destination are the annotated boxes. The context depends on
``DataConfig.context``:

- ``"detector"`` (default): all objects of the image, the target among them, as a simulated detector finds them
  (jittered boxes, a few misses; :mod:`crt_core.features.detector`), top-to-bottom then left-to-right by box
  centre, at most ``max_context``: the same context block for every target of an image.
- ``"annotated_nearest"``: the other annotated objects, nearest (box centre, pixels) to the target first, ties
  broken by annotation order, at most ``max_context`` (:func:`context_order`).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from torch import Tensor

from crt_core.config import DataConfig, FeatureConfig
from crt_core.data.bins import load_bin_layout, quadrant_bins
from crt_core.data.records import DEST_CODES, BBox
from crt_core.features.backbones import Backbone, extract_grid, extract_pooled
from crt_core.features.detector import check_context_config, reading_order, simulate_detections
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_TARGET, FeatureBatch


def image_to_tensor(image: Image.Image) -> Tensor:
    """A PIL image → (3, H, W) float32 RGB in [0, 1]."""
    arr = np.array(image.convert("RGB"), dtype=np.uint8)       # (H, W, 3), a writable copy
    return torch.from_numpy(arr).permute(2, 0, 1).float().div_(255.0)


def load_image(path: str | Path) -> Tensor:
    """An image file → (3, H, W) float32 in [0, 1]; a clear error for a missing or undecodable file."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: image file not found")
    try:
        with Image.open(p) as im:
            return image_to_tensor(im)
    except (OSError, ValueError, Image.DecompressionBombError) as err:
        raise ValueError(f"{p}: cannot decode image ({err})") from None


def margin_box(box: BBox, margin: float, image_w: int, image_h: int) -> tuple[int, int, int, int]:
    """Integer pixel bounds (x0, y0, x1, y1), x1/y1 exclusive, of ``box`` grown by ``margin`` x its width/height
    on each side and clipped to the image. Raises ValueError for an empty box or one outside the image."""
    if not (box.width > 0 and box.height > 0) or not all(math.isfinite(v) for v in box.xyxy):
        raise ValueError(f"box {box.xyxy} must have a finite, positive width and height")
    if margin < 0:
        raise ValueError(f"crop_margin must be >= 0, got {margin}")
    x0, y0, x1, y1 = box.xyxy
    dx, dy = margin * box.width, margin * box.height
    x0, y0 = max(0, math.floor(x0 - dx)), max(0, math.floor(y0 - dy))
    x1, y1 = min(image_w, math.ceil(x1 + dx)), min(image_h, math.ceil(y1 + dy))
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"box {box.xyxy} lies outside the {image_w}x{image_h} image")
    return x0, y0, x1, y1


def crop_region(image: Tensor, box: BBox, margin: float, size: int) -> Tensor:
    """image (3, H, W) → the margin crop of ``box`` resized to (3, size, size) (bilinear, antialias)."""
    _, h, w = image.shape
    x0, y0, x1, y1 = margin_box(box, margin, w, h)
    crop = image[:, y0:y1, x0:x1].unsqueeze(0)                  # (1, 3, hc, wc)
    return F.interpolate(crop, size=(size, size), mode="bilinear", antialias=True, align_corners=False)[0]


def resize_whole(image: Tensor, grid_size: Sequence[int]) -> Tensor:
    """image (3, H, W) → (3, Hi, Wi) with ``grid_size`` = (Wi, Hi), the backbone input for grid features."""
    wi, hi = int(grid_size[0]), int(grid_size[1])
    return F.interpolate(image.unsqueeze(0), size=(hi, wi), mode="bilinear", antialias=True,
                         align_corners=False)[0]


def normalised_box(box: BBox, image_w: float, image_h: float) -> tuple[float, float, float, float]:
    """x_G of ``box`` clipped to the image."""
    return box.clipped(image_w, image_h).normalised(image_w, image_h)


def context_order(target: int, boxes: Sequence[BBox], max_context: int) -> list[int]:
    """Indices of the other boxes, nearest centre (Euclidean, pixels) to ``boxes[target]`` first, ties by
    index, at most ``max_context`` of them."""
    if not 0 <= target < len(boxes):
        raise IndexError(f"target index {target} out of range for {len(boxes)} boxes")
    tx, ty = boxes[target].center
    others = [i for i in range(len(boxes)) if i != target]
    others.sort(key=lambda i: ((boxes[i].center[0] - tx) ** 2 + (boxes[i].center[1] - ty) ** 2, i))
    return others[:max(0, max_context)]


def same_box(a: BBox, b: BBox, tol: float = 1.0) -> bool:
    """Two boxes whose corners agree within ``tol`` pixels (a user's copy of the target box)."""
    return all(abs(u - v) <= tol for u, v in zip(a.xyxy, b.xyxy))


def query_context(target_box: BBox, context_boxes: Sequence[BBox], data_cfg: DataConfig,
                  includes_target: bool = False) -> list[BBox]:
    """The context regions of one query (a user image), ordered and capped as a dataset's are.

    ``"detector"``: the given boxes plus the target box (unless ``includes_target`` says the boxes are a whole
    detector output already, or one of them is within 1 px of the target), in :func:`reading_order`, the first
    ``max_context``. ``"annotated_nearest"``: the given boxes, nearest to the target first (:func:`context_order`).
    """
    check_context_config(data_cfg)
    boxes = list(context_boxes)
    if data_cfg.context == "annotated_nearest":
        all_boxes = [target_box, *boxes]
        return [all_boxes[i] for i in context_order(0, all_boxes, data_cfg.max_context)]
    if not includes_target and not any(same_box(b, target_box) for b in boxes):
        boxes.append(target_box)
    return [boxes[i] for i in reading_order(boxes)][:max(0, data_cfg.max_context)]


def scene_context_boxes(image_file: str, boxes: Sequence[BBox], target: int, data_cfg: DataConfig,
                        width: float, height: float) -> list[BBox]:
    """The context boxes a dataset sample gets (what the feature store crops): the image's detections in
    ``"detector"`` mode (``target`` is not used), the nearest other annotated boxes in ``"annotated_nearest"``."""
    check_context_config(data_cfg)
    if data_cfg.context == "annotated_nearest":
        return [boxes[i] for i in context_order(target, boxes, data_cfg.max_context)]
    return simulate_detections(image_file, boxes, width, height, data_cfg).boxes[:max(0, data_cfg.max_context)]


def source_bin_index(target_box: Tensor, bin_boxes: Tensor) -> int:
    """The bin holding the target: target_box (4,), bin_boxes (4, 4) normalised xyxy in DEST_CODES order → the
    index of the bin whose box contains the target's centre (the nearest bin centre among several, or among all
    when none contains it)."""
    cx, cy = float(target_box[0] + target_box[2]) / 2, float(target_box[1] + target_box[3]) / 2
    inside = (bin_boxes[:, 0] <= cx) & (cx <= bin_boxes[:, 2]) & (bin_boxes[:, 1] <= cy) & (cy <= bin_boxes[:, 3])
    centres = (bin_boxes[:, :2] + bin_boxes[:, 2:]) / 2                                  # (4, 2)
    dist = ((centres - torch.tensor([cx, cy], dtype=centres.dtype)) ** 2).sum(dim=1)      # (4,)
    if bool(inside.any()):
        dist = torch.where(inside, dist, torch.full_like(dist, float("inf")))
    return int(dist.argmin())


def assemble_regions(target_feat: Tensor, target_box: Tensor, dest_feat: Tensor, dest_box: Tensor,
                     context_feats: Tensor, context_boxes: Tensor, num_regions: int
                     ) -> tuple[Tensor, Tensor, Tensor]:
    """One sample's regions in CRB order [targ, dest, cont...], zero-padded to ``num_regions``.

    target_feat, dest_feat (D,); target_box, dest_box (4,); context_feats (C, D); context_boxes (C, 4)
    → feats (R, D), boxes (R, 4), roles (R,) long.
    """
    n_ctx = context_feats.shape[0]
    if n_ctx + 2 > num_regions:
        raise ValueError(f"{n_ctx} context regions do not fit in {num_regions} regions (max_context + 2)")
    d = target_feat.shape[-1]
    feats = torch.zeros(num_regions, d, dtype=torch.float32)
    boxes = torch.zeros(num_regions, 4, dtype=torch.float32)
    roles = torch.zeros(num_regions, dtype=torch.long)          # ROLE_PAD = 0
    feats[0], boxes[0], roles[0] = target_feat, target_box, ROLE_TARGET
    feats[1], boxes[1], roles[1] = dest_feat, dest_box, ROLE_DESTINATION
    if n_ctx:
        feats[2:2 + n_ctx], boxes[2:2 + n_ctx], roles[2:2 + n_ctx] = context_feats, context_boxes, ROLE_CONTEXT
    return feats, boxes, roles


def stack_batch(rows: Sequence[tuple[Tensor, Tensor, Tensor]], grids: Sequence[Tensor] | None = None
                ) -> FeatureBatch:
    """Per-sample (feats (R, D), boxes (R, 4), roles (R,)) and optional grids (Hg, Wg, D) → a FeatureBatch.
    ``target_feat``/``target_box`` are region 0 (ABEN reuses the target crop's pooled feature)."""
    if not rows:
        raise ValueError("cannot build a FeatureBatch from zero samples")
    feats = torch.stack([r[0] for r in rows])                   # (B, R, D)
    boxes = torch.stack([r[1] for r in rows])                   # (B, R, 4)
    roles = torch.stack([r[2] for r in rows])                   # (B, R)
    grid = None if grids is None else torch.stack([g.float() for g in grids])  # (B, Hg, Wg, D)
    return FeatureBatch(region_feats=feats, region_boxes=boxes, region_roles=roles, grid=grid,
                        target_feat=feats[:, 0].clone(), target_box=boxes[:, 0].clone())


def _as_image_tensor(image: Tensor | Image.Image | str | Path) -> Tensor:
    if isinstance(image, Tensor):
        if image.ndim != 3 or image.shape[0] != 3:
            raise ValueError(f"image tensor must be (3, H, W) in [0, 1], got shape {tuple(image.shape)}")
        return image.float()
    if isinstance(image, Image.Image):
        return image_to_tensor(image)
    return load_image(image)


def features_for_query(image: Tensor | Image.Image | str | Path, target_box: BBox, dest: str,
                       context_boxes: Sequence[BBox], backbone: Backbone, feat_cfg: FeatureConfig,
                       data_cfg: DataConfig, bins: dict[str, BBox] | None = None,
                       data_dir: str | Path | None = None, with_grid: bool = True,
                       progress: bool = False, context_includes_target: bool = False,
                       with_source_bin: bool = False) -> FeatureBatch:
    """A one-sample FeatureBatch for an arbitrary image, target box, destination and context boxes
    (``crt generate`` on a user image). Context boxes are ordered and capped like a dataset's
    (:func:`query_context`: in ``"detector"`` mode the target box joins them unless ``context_includes_target``).

    ``bins``: the bin boxes; default ``load_bin_layout(data_dir)`` when ``data_dir`` is given, else the image's
    quadrants. ``with_source_bin`` (a ``model.crt.source_bin`` checkpoint): the batch also carries the bin holding
    the target (:func:`source_bin_index`), as :meth:`crt_core.features.cache.FeatureStore.with_source_bins` fills
    it for a dataset.
    """
    if dest not in DEST_CODES:
        raise ValueError(f"dest must be one of {DEST_CODES}, got {dest!r}")
    img = _as_image_tensor(image)                                # (3, H, W)
    _, h, w = img.shape
    if bins is None:
        bins = load_bin_layout(data_dir, w, h) if data_dir is not None else quadrant_bins(0.0, 0.0, w, h)
    regions = [target_box, bins[dest], *query_context(target_box, context_boxes, data_cfg, context_includes_target)]
    n_query = len(regions)
    if with_source_bin:
        bin_boxes = torch.tensor([normalised_box(bins[c], w, h) for c in DEST_CODES], dtype=torch.float32)  # (4, 4)
        source = DEST_CODES[source_bin_index(torch.tensor(normalised_box(target_box, w, h)), bin_boxes)]
        regions.append(bins[source])
    crops = (crop_region(img, b, feat_cfg.crop_margin, feat_cfg.crop_size) for b in regions)
    feats = extract_pooled(backbone, crops, total=len(regions), batch_size=feat_cfg.batch_size,
                           progress=progress)                   # (2 + C [+ 1], D)
    boxes = torch.tensor([normalised_box(b, w, h) for b in regions], dtype=torch.float32)  # (2 + C [+ 1], 4)
    row = assemble_regions(feats[0], boxes[0], feats[1], boxes[1], feats[2:n_query], boxes[2:n_query],
                           data_cfg.max_context + 2)
    grids = None
    if with_grid:
        grids = [extract_grid(backbone, [resize_whole(img, feat_cfg.grid_size)], total=1, progress=progress)[0]]
    batch = stack_batch([row], grids)
    if with_source_bin:
        batch.source_bin_feat, batch.source_bin_box = feats[-1:], boxes[-1:]          # (1, D), (1, 4)
    return batch
