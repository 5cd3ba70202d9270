"""Synthetic PFN-PIC scenes: the bin layout, object placement and PIL rendering (docs/design.md §4).

A scene imitates the real PFN-PIC photographs (``../shared/reference/pfn-pic-example-scene.png`` beside the checkout): a top view of
four translucent plastic bins in a 2x2 layout on a dark carpet, each bin floor covered by a sheet of white paper,
with everyday objects lying inside the bins and an AR-marker card beside them. Everything scales with the image
width, so the 320x252 smoke images are the 640x504 ones at half size.

Rendering: every object is drawn as a top-view silhouette on its own RGBA sprite at 2x resolution (a cheap
anti-aliasing), rotated, reduced, shaded by a light direction and dropped on the scene with a soft shadow. The
box stored for the object is the extent of its rendered sprite, so the annotation is true of the pixels.
Randomness comes only from the ``numpy.random.Generator`` passed in, so a scene is a pure function of its seed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw, ImageFilter

from crt_core.data.records import DEST_CODES, BBox
from crt_core.errors import UserError
from crt_core.data.synth_objects import (CATEGORIES, COLOURS, PALETTE, PATTERNS, SCALE_RANGE, Category,  # noqa: F401
                                         ObjectSpec, sample_colours, sample_object_types, sample_type, weighted_choice)
from crt_core.data.synth_sprites import SUPERSAMPLE, render_sprite  # noqa: F401

MIN_OBJECTS, MAX_OBJECTS = 16, 30   # per image, like PFN-PIC (en.train averages 24, en.validation 17.6)
MAX_PER_BIN = 9
FILL_LIMIT = 0.42               # at most this share of a bin's paper is covered by object rectangles
PLACEMENT_TRIES = 50            # random positions tried before an object is shrunk by 10 %
# Mean RGB gains: the reference photograph's warm indoor light (its paper reads about (240, 210, 160)).
WHITE_BALANCE = np.array([1.0, 0.9, 0.72])

# ----------------------------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class BinLayout:
    """Pixel geometry of the four bins: outer boxes (what ``bins.json`` stores) and the paper each floor has."""

    width: int
    height: int
    outer: dict[str, BBox]
    paper: dict[str, BBox]

    @property
    def unit(self) -> float:
        """Pixels per pixel of the 640-wide default image."""
        return self.width / 640.0


def default_bin_layout(width: int, height: int) -> BinLayout:
    """The 2x2 bins as in the reference photograph: the bin area spans 10.5-87.5 % of the width and 4.5-96.5 % of
    the height, with a small gap between bins; walls take 8.5 % of a bin on each side."""
    if width < 64 or height < 48:
        raise UserError(f"data.image_width/data.image_height {width}x{height}: too small for a synthetic scene "
                        f"(min 64x48)")
    x0, x1, y0, y1 = 0.105 * width, 0.875 * width, 0.045 * height, 0.965 * height
    gap = 0.008 * width
    mx, my = (x0 + x1) / 2, (y0 + y1) / 2
    spans = {"tl": (x0, y0, mx - gap / 2, my - gap / 2), "tr": (mx + gap / 2, y0, x1, my - gap / 2),
             "bl": (x0, my + gap / 2, mx - gap / 2, y1), "br": (mx + gap / 2, my + gap / 2, x1, y1)}
    outer, paper = {}, {}
    for code, (a, b, c, d) in spans.items():
        a, b, c, d = round(a), round(b), round(c), round(d)
        outer[code] = BBox(float(a), float(b), float(c - a), float(d - b))
        wall_x, wall_y = 0.085 * (c - a), 0.085 * (d - b)
        pa, pb, pc, pd = round(a + wall_x), round(b + wall_y), round(c - wall_x), round(d - wall_y)
        paper[code] = BBox(float(pa), float(pb), float(pc - pa), float(pd - pb))
    return BinLayout(width, height, outer, paper)


def assign_bins(rng: np.random.Generator, n: int) -> list[str]:
    """Spread ``n`` objects over the four bins, roughly evenly with some imbalance, at most MAX_PER_BIN each."""
    if n > 4 * MAX_PER_BIN:
        raise ValueError(f"{n} objects do not fit {MAX_PER_BIN} per bin")
    counts = np.full(4, n // 4)
    counts[rng.permutation(4)[: n % 4]] += 1
    for _ in range(int(rng.integers(0, 4))):    # move a few objects between bins
        a, b = rng.permutation(4)[:2]
        if counts[a] > 2 and counts[b] < MAX_PER_BIN:
            counts[a] -= 1
            counts[b] += 1
    bins = [code for code, k in zip(DEST_CODES, counts) for _ in range(int(k))]
    return [bins[i] for i in rng.permutation(len(bins))]


def _corners(cx: float, cy: float, length: float, width: float, angle: float, pad: float = 0.0) -> np.ndarray:
    """(4, 2) corners of the rotated rectangle (image y points down, PIL rotates counter-clockwise)."""
    t = math.radians(angle)
    c, s = math.cos(t), math.sin(t)
    hw, hl = width / 2 + pad, length / 2 + pad
    local = np.array([[-hw, -hl], [hw, -hl], [hw, hl], [-hw, hl]])
    rot = np.array([[c, s], [-s, c]])           # counter-clockwise on screen
    return local @ rot.T + np.array([cx, cy])


def rectangles_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex quadrilaterals given as (4, 2) corner arrays."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def place_objects(rng: np.random.Generator, layout: BinLayout, specs: list[ObjectSpec]) -> None:
    """Give each spec a centre, angle and size inside its bin's paper, with no two rectangles overlapping.

    Objects of a crowded bin are scaled down together so that they cover at most FILL_LIMIT of the paper; an
    object that finds no free spot in PLACEMENT_TRIES random positions is shrunk by 10 % and tried again."""
    for code in DEST_CODES:
        members = [s for s in specs if s.bin == code]
        paper = layout.paper[code]
        pw = paper.width
        for s in members:
            cat = CATEGORIES[s.category]
            s.scale = float(np.exp(rng.uniform(*np.log(SCALE_RANGE))))
            s.length, s.width = cat.length * pw * s.scale, cat.width * pw * s.scale
            s.angle = float(rng.uniform(0, 360))
        area = sum(s.length * s.width for s in members)
        if area > FILL_LIMIT * paper.width * paper.height:
            shrink = math.sqrt(FILL_LIMIT * paper.width * paper.height / area)
            for s in members:
                s.length, s.width, s.scale = s.length * shrink, s.width * shrink, s.scale * shrink
        placed: list[tuple[float, float, float, np.ndarray]] = []     # (cx, cy, radius, corners)
        gap = 2.0 * layout.unit
        for s in sorted(members, key=lambda m: -m.length * m.width):
            for _attempt in range(40):
                found = False
                for _ in range(PLACEMENT_TRIES):
                    ext = _corners(0, 0, s.length, s.width, s.angle)
                    hx, hy = np.abs(ext[:, 0]).max(), np.abs(ext[:, 1]).max()
                    lo_x, hi_x = paper.x + hx + gap, paper.x + paper.width - hx - gap
                    lo_y, hi_y = paper.y + hy + gap, paper.y + paper.height - hy - gap
                    if lo_x >= hi_x or lo_y >= hi_y:
                        break
                    cx, cy = float(rng.uniform(lo_x, hi_x)), float(rng.uniform(lo_y, hi_y))
                    rect = _corners(cx, cy, s.length, s.width, s.angle, pad=gap / 2)
                    radius = math.hypot(s.length, s.width) / 2 + gap
                    if not any((cx - px) ** 2 + (cy - py) ** 2 < (radius + pr) ** 2 and rectangles_overlap(rect, p)
                               for px, py, pr, p in placed):
                        s.cx, s.cy = cx, cy
                        placed.append((cx, cy, radius, rect))
                        found = True
                        break
                if found:
                    break
                s.length, s.width, s.scale = s.length * 0.9, s.width * 0.9, s.scale * 0.9
            else:
                raise RuntimeError(f"could not place a {s.category} in bin {code} after 40 shrinks")


# ----------------------------------------------------------------------------------------------- background
@lru_cache(maxsize=4)
def render_background(width: int, height: int) -> Image.Image:
    """Dark carpet, four translucent bins with white paper floors and an AR-marker card (fixed per size)."""
    layout = default_bin_layout(width, height)
    u = layout.unit
    rng = np.random.default_rng(12345)
    carpet = rng.normal(0, 9, (height // 2 + 1, width // 2 + 1)).astype(np.float32)
    carpet = np.kron(carpet, np.ones((2, 2), np.float32))[:height, :width]
    base = np.stack([carpet + 50, carpet + 47, carpet + 47], -1)
    img = Image.fromarray(np.clip(base, 0, 255).astype(np.uint8), "RGB").filter(ImageFilter.GaussianBlur(0.7 * u))
    img = img.convert("RGBA")
    # AR-marker card on the right, as in the reference photograph.
    card = Image.new("RGBA", img.size, (0, 0, 0, 0))
    cd = ImageDraw.Draw(card)
    cx0, cx1 = 0.885 * width, 0.995 * width
    cd.rectangle([cx0, 0.3 * height, cx1, 0.67 * height], fill=(226, 222, 212, 255))
    marker_rng = np.random.default_rng(7)
    for my in (0.33 * height, 0.52 * height):
        s = (cx1 - cx0) * 0.7
        mx = cx0 + (cx1 - cx0) * 0.15
        cd.rectangle([mx, my, mx + s, my + s], fill=(20, 20, 22, 255))
        cell = s / 6
        bits = marker_rng.random((4, 4)) < 0.5
        for i in range(4):
            for j in range(4):
                if bits[i, j]:
                    cd.rectangle([mx + cell * (j + 1), my + cell * (i + 1), mx + cell * (j + 2) - 1,
                                  my + cell * (i + 2) - 1], fill=(235, 235, 230, 255))
    img = Image.alpha_composite(img, card)
    # Bins: translucent rim, inner walls getting lighter towards the floor, grey plastic floor, white paper.
    over = Image.new("RGBA", img.size, (0, 0, 0, 0))
    od = ImageDraw.Draw(over)
    for code in DEST_CODES:
        o, p = layout.outer[code], layout.paper[code]
        x0, y0, x1, y1 = o.xyxy
        od.rounded_rectangle([x0, y0, x1, y1], radius=6 * u, fill=(196, 198, 200, 170),
                             outline=(232, 232, 234, 220), width=max(1, int(2 * u)))
        steps = 5
        px0, py0, px1, py1 = p.xyxy
        for k in range(steps):
            f = (k + 1) / (steps + 1)
            ix0, iy0 = x0 + (px0 - x0) * f * 0.9, y0 + (py0 - y0) * f * 0.9
            ix1, iy1 = x1 - (x1 - px1) * f * 0.9, y1 - (y1 - py1) * f * 0.9
            g = int(150 + 70 * f)
            od.rectangle([ix0, iy0, ix1, iy1], fill=(g, g, g, 200))
        od.rectangle([px0 - 3 * u, py0 - 3 * u, px1 + 3 * u, py1 + 3 * u], fill=(222, 220, 214, 255))
        od.rectangle([px0, py0, px1, py1], fill=(247, 243, 232, 255))
        hx0, hx1 = (x0 - 3 * u, x0 + 5 * u) if code in ("tl", "bl") else (x1 - 5 * u, x1 + 3 * u)
        hy = y0 + (y1 - y0) * 0.3
        od.rounded_rectangle([hx0, hy, hx1, hy + (y1 - y0) * 0.2], radius=2 * u, fill=(226, 226, 230, 235))
    return Image.alpha_composite(img, over)


# ----------------------------------------------------------------------------------------------- scene
def compose_scene(rng: np.random.Generator, layout: BinLayout, specs: list[ObjectSpec],
                  sprites: list[Image.Image]) -> Image.Image:
    """Drop shadows and sprites on the background, then apply lighting jitter and sensor noise."""
    img = render_background(layout.width, layout.height).copy()
    u = layout.unit
    off = (int(round(2 * u)), int(round(3 * u)))
    for spec, sprite in zip(specs, sprites):
        x = int(round(spec.cx - sprite.width / 2))
        y = int(round(spec.cy - sprite.height / 2))
        alpha = sprite.getchannel("A")
        shadow = Image.new("RGBA", sprite.size, (0, 0, 0, 0))
        shadow.putalpha(alpha.point(lambda a: a * 0.35).filter(ImageFilter.GaussianBlur(1.5 * u)))
        img.alpha_composite(shadow, (x + off[0], y + off[1]))
        img.alpha_composite(sprite, (x, y))
    arr = np.asarray(img.convert("RGB")).astype(np.float32)
    h, w = arr.shape[:2]
    gain = rng.uniform(0.9, 1.05) * (WHITE_BALANCE + rng.normal(0, 0.025, 3))   # brightness, white balance
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    gx, gy = rng.normal(0, 0.06, 2)
    vign = 1 - 0.07 * (((xx / w - 0.5) ** 2 + (yy / h - 0.5) ** 2) / 0.5)
    illum = (1 + gx * (xx / w - 0.5) + gy * (yy / h - 0.5)) * vign
    arr = arr * illum[..., None] * gain[None, None, :].astype(np.float32)
    arr += rng.normal(0, rng.uniform(1.5, 4.0), arr.shape).astype(np.float32)  # sensor noise
    return Image.fromarray(np.clip(arr + 0.5, 0, 255).astype(np.uint8), "RGB")


def sprite_bbox(spec: ObjectSpec, sprite: Image.Image, width: int, height: int) -> BBox:
    """The pixel extent of the drawn sprite (alpha > 50 %) in image coordinates."""
    x = int(round(spec.cx - sprite.width / 2))
    y = int(round(spec.cy - sprite.height / 2))
    box = sprite.getchannel("A").point(lambda a: 255 if a > 127 else 0).getbbox()
    if box is None:
        raise RuntimeError(f"empty sprite for a {spec.category}")
    x0, y0, x1, y1 = box
    return BBox(float(x + x0), float(y + y0), float(x1 - x0), float(y1 - y0)).clipped(width, height)
