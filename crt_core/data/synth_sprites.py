"""Top-view sprites of the synthetic PFN-PIC's objects (docs/design.md §4): one drawer per category, then the
instance's pattern (stripes, dots or checks painted in the second colour over the main-colour area), a shiny
metal highlight, rotation, 2x box reduction and directional shading. Randomness comes only from the
``numpy.random.Generator`` passed in."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from PIL import Image, ImageDraw

from crt_core.data.synth_objects import CATEGORIES, PALETTE, RGB, ObjectSpec, weighted_choice

SUPERSAMPLE = 2                 # sprites are drawn at 2x and box-reduced


def _clamp(v: float) -> int:
    return int(min(255, max(0, round(v))))


def shade(c: RGB, f: float) -> RGB:
    """Darken (f < 1) or lighten (f > 1, towards white) a colour."""
    if f <= 1:
        return (_clamp(c[0] * f), _clamp(c[1] * f), _clamp(c[2] * f))
    g = f - 1
    return (_clamp(c[0] + (255 - c[0]) * g), _clamp(c[1] + (255 - c[1]) * g), _clamp(c[2] + (255 - c[2]) * g))


def jitter_colour(rng: np.random.Generator, c: RGB, amount: float = 14.0) -> RGB:
    d = rng.normal(0, amount, 3) + rng.normal(0, amount / 2)
    return (_clamp(c[0] + d[0]), _clamp(c[1] + d[1]), _clamp(c[2] + d[2]))


@dataclass
class Paint:
    """The RGB values one sprite uses."""

    main: RGB
    second: RGB
    two_tone: bool
    label: bool
    ink: RGB = (40, 40, 44)
    paper: RGB = (240, 240, 236)
    metal: RGB = (196, 198, 204)


def _text_marks(d: ImageDraw.ImageDraw, box: tuple[float, float, float, float], ink: RGB,
                rng: np.random.Generator) -> None:
    """A few short strokes that read as printed text from a distance."""
    x0, y0, x1, y1 = box
    w, h = x1 - x0, y1 - y0
    if w < 6 or h < 6:
        return
    rows = max(1, min(4, int(h / max(w, 1) * 2) + 1))
    for r in range(rows):
        yy = y0 + h * (r + 0.5) / rows
        xa = x0 + w * rng.uniform(0.1, 0.3)
        xb = x0 + w * rng.uniform(0.6, 0.9)
        d.line([(xa, yy), (xb, yy)], fill=ink + (255,), width=max(1, int(min(w, h) * 0.08)))


def _draw_can(d, w, h, p: Paint, rng) -> None:
    d.rounded_rectangle([0, 0, w - 1, h - 1], radius=w * 0.12, fill=p.main + (255,))
    end = h * 0.07
    d.rectangle([0, 0, w - 1, end], fill=p.metal + (255,))
    d.rectangle([0, h - 1 - end, w - 1, h - 1], fill=shade(p.metal, 0.85) + (255,))
    if p.two_tone:
        d.rectangle([0, h * 0.35, w - 1, h * 0.65], fill=p.second + (255,))
    if p.label:
        d.rectangle([w * 0.15, h * 0.2, w * 0.85, h * 0.32], fill=p.paper + (255,))
        _text_marks(d, (w * 0.15, h * 0.2, w * 0.85, h * 0.32), p.ink, rng)
    d.rectangle([w * 0.22, end, w * 0.32, h - end], fill=shade(p.main, 1.35) + (255,))


def _draw_bottle(d, w, h, p: Paint, rng) -> None:
    neck = w * 0.4
    d.rounded_rectangle([0, h * 0.26, w - 1, h - 1], radius=w * 0.2, fill=p.main + (255,))
    d.polygon([(0, h * 0.30), (w - 1, h * 0.30), ((w + neck) / 2, h * 0.13), ((w - neck) / 2, h * 0.13)],
              fill=p.main + (255,))
    cap = p.second if p.two_tone else shade(p.main, 0.6)
    d.rectangle([(w - neck) / 2, 0, (w + neck) / 2, h * 0.14], fill=cap + (255,))
    if p.two_tone:
        d.rectangle([0, h * 0.5, w - 1, h * 0.75], fill=p.second + (255,))
    elif p.label:
        d.rectangle([0, h * 0.5, w - 1, h * 0.75], fill=p.paper + (255,))
        _text_marks(d, (w * 0.1, h * 0.52, w * 0.9, h * 0.73), p.ink, rng)
    d.rectangle([w * 0.2, h * 0.3, w * 0.32, h * 0.95], fill=shade(p.main, 1.3) + (255,))


def _draw_box(d, w, h, p: Paint, rng) -> None:
    d.rectangle([0, 0, w - 1, h - 1], fill=p.main + (255,), outline=shade(p.main, 0.7) + (255,),
                width=max(1, int(w * 0.04)))
    if p.two_tone:
        d.polygon([(0, h * 0.55), (w - 1, h * 0.25), (w - 1, h - 1), (0, h - 1)], fill=p.second + (255,))
    if p.label:
        d.rectangle([w * 0.15, h * 0.15, w * 0.85, h * 0.4], fill=p.paper + (255,))
        _text_marks(d, (w * 0.15, h * 0.15, w * 0.85, h * 0.4), p.ink, rng)
    else:
        _text_marks(d, (w * 0.2, h * 0.6, w * 0.8, h * 0.85), shade(p.main, 0.45), rng)


def _draw_tube(d, w, h, p: Paint, rng) -> None:
    d.polygon([(0, h - 1), (w - 1, h - 1), (w * 0.8, h * 0.16), (w * 0.2, h * 0.16)], fill=p.main + (255,))
    cap = p.second if p.two_tone else p.paper
    d.rectangle([w * 0.28, 0, w * 0.72, h * 0.17], fill=cap + (255,))
    for k in range(3):
        yy = h * (0.93 - 0.03 * k)
        d.line([(0, yy), (w - 1, yy)], fill=shade(p.main, 0.7) + (255,), width=1)
    if p.two_tone:
        d.rectangle([w * 0.08, h * 0.45, w * 0.92, h * 0.62], fill=p.second + (255,))
    if p.label:
        _text_marks(d, (w * 0.15, h * 0.25, w * 0.85, h * 0.42), p.ink, rng)


def _draw_cup(d, w, h, p: Paint, rng) -> None:
    r = min(h, w * 0.8)
    d.rounded_rectangle([r * 0.75, h / 2 - r * 0.12, w - 1, h / 2 + r * 0.12], radius=r * 0.1,
                        fill=shade(p.main, 0.85) + (255,))
    d.ellipse([0, (h - r) / 2, r, (h + r) / 2], fill=p.main + (255,))
    inner = p.second if p.two_tone else shade(p.main, 0.6)
    m = r * 0.12
    d.ellipse([m, (h - r) / 2 + m, r - m, (h + r) / 2 - m], fill=inner + (255,))


def _draw_ball(d, w, h, p: Paint, rng) -> None:
    d.ellipse([0, 0, w - 1, h - 1], fill=p.main + (255,))
    if p.two_tone:
        d.pieslice([0, 0, w - 1, h - 1], 20, 200, fill=p.second + (255,))
    d.ellipse([w * 0.22, h * 0.18, w * 0.42, h * 0.36], fill=shade(p.main, 1.5) + (255,))


def _draw_sandal(d, w, h, p: Paint, rng) -> None:
    d.ellipse([0, 0, w - 1, h * 0.62], fill=p.main + (255,))
    d.ellipse([w * 0.1, h * 0.4, w * 0.9, h - 1], fill=p.main + (255,))
    d.rectangle([w * 0.1, h * 0.3, w * 0.9, h * 0.7], fill=p.main + (255,))
    strap = p.second if p.two_tone else shade(p.main, 0.6)
    t = max(1, int(w * 0.14))
    d.line([(w * 0.5, h * 0.15), (w * 0.08, h * 0.5)], fill=strap + (255,), width=t)
    d.line([(w * 0.5, h * 0.15), (w * 0.92, h * 0.5)], fill=strap + (255,), width=t)


def _draw_glove(d, w, h, p: Paint, rng) -> None:
    fill = p.main + (255,)
    d.rounded_rectangle([w * 0.18, h * 0.38, w * 0.88, h - 1], radius=w * 0.15, fill=fill)
    for k, top in enumerate((0.08, 0.0, 0.04, 0.14)):
        x0 = w * (0.2 + 0.17 * k)
        d.rounded_rectangle([x0, h * top, x0 + w * 0.15, h * 0.5], radius=w * 0.07, fill=fill)
    d.polygon([(w * 0.2, h * 0.55), (0, h * 0.32), (w * 0.08, h * 0.28), (w * 0.3, h * 0.5)], fill=fill)
    if p.two_tone:
        d.rectangle([w * 0.18, h * 0.82, w * 0.88, h - 1], fill=p.second + (255,))


def _draw_snack_bag(d, w, h, p: Paint, rng) -> None:
    d.rectangle([0, h * 0.06, w - 1, h * 0.94], fill=p.main + (255,))
    teeth = 7
    for edge, sign in ((h * 0.06, -1), (h * 0.94, 1)):
        pts = [(0, edge)]
        for k in range(teeth):
            pts += [((k + 0.5) * w / teeth, edge + sign * h * 0.05), ((k + 1) * w / teeth, edge)]
        d.polygon(pts, fill=shade(p.main, 1.2) + (255,))
    if p.two_tone:
        d.ellipse([w * 0.15, h * 0.3, w * 0.85, h * 0.75], fill=p.second + (255,))
    if p.label:
        d.rectangle([w * 0.1, h * 0.12, w * 0.9, h * 0.26], fill=p.paper + (255,))
        _text_marks(d, (w * 0.1, h * 0.12, w * 0.9, h * 0.26), p.ink, rng)


def _draw_jar(d, w, h, p: Paint, rng) -> None:
    d.ellipse([0, 0, w - 1, h - 1], fill=shade(p.main, 0.8) + (255,))
    lid = p.second if p.two_tone else p.main
    m = w * 0.08
    d.ellipse([m, m, w - 1 - m, h - 1 - m], fill=lid + (255,))
    for f in (0.22, 0.3):
        d.ellipse([w * f, h * f, w * (1 - f), h * (1 - f)], outline=shade(lid, 0.75) + (255,), width=1)


def _draw_tissue_box(d, w, h, p: Paint, rng) -> None:
    base = p.paper if p.two_tone else p.main
    pattern = p.main if p.two_tone else shade(p.main, 0.8)
    d.rectangle([0, 0, w - 1, h - 1], fill=base + (255,))
    d.chord([-w * 0.5, -h * 0.1, w * 0.35, h * 1.1], 270, 90, fill=pattern + (255,))
    d.chord([w * 0.65, -h * 0.1, w * 1.5, h * 1.1], 90, 270, fill=pattern + (255,))
    if p.two_tone:
        d.chord([-w * 0.45, 0, w * 0.25, h], 270, 90, fill=p.second + (255,))
    d.rounded_rectangle([w * 0.33, h * 0.28, w * 0.67, h * 0.72], radius=w * 0.12, fill=(250, 250, 250, 255),
                        outline=shade(base, 0.75) + (255,), width=1)


def _draw_spray_bottle(d, w, h, p: Paint, rng) -> None:
    d.rounded_rectangle([w * 0.05, h * 0.34, w * 0.95, h - 1], radius=w * 0.25, fill=p.main + (255,))
    d.rectangle([w * 0.33, h * 0.24, w * 0.67, h * 0.36], fill=shade(p.main, 0.8) + (255,))
    head = p.second if p.two_tone else shade(p.main, 0.55)
    d.polygon([(w * 0.2, h * 0.25), (w * 0.85, h * 0.25), (w * 0.7, h * 0.02), (w * 0.35, h * 0.02)],
              fill=head + (255,))
    d.rectangle([w * 0.44, 0, w * 0.58, h * 0.05], fill=shade(head, 0.7) + (255,))
    if p.label:
        d.rectangle([w * 0.12, h * 0.55, w * 0.88, h * 0.78], fill=p.paper + (255,))
        _text_marks(d, (w * 0.12, h * 0.55, w * 0.88, h * 0.78), p.ink, rng)


def _draw_sponge(d, w, h, p: Paint, rng) -> None:
    d.rounded_rectangle([0, 0, w - 1, h - 1], radius=w * 0.12, fill=p.main + (255,))
    if p.two_tone:
        d.rounded_rectangle([0, 0, w - 1, h * 0.32], radius=w * 0.12, fill=p.second + (255,))
    for _ in range(8):
        x, y = rng.uniform(0.1, 0.9) * w, rng.uniform(0.4, 0.9) * h
        d.ellipse([x - 1, y - 1, x + 1, y + 1], fill=shade(p.main, 0.8) + (255,))


def _draw_plastic_wrap(d, w, h, p: Paint, rng) -> None:
    d.rectangle([0, 0, w - 1, h - 1], fill=p.main + (255,), outline=shade(p.main, 0.7) + (255,), width=1)
    end = p.second if p.two_tone else shade(p.main, 0.8)
    d.rectangle([0, h * 0.78, w - 1, h - 1], fill=end + (255,))
    if p.label:
        d.rectangle([w * 0.15, h * 0.25, w * 0.85, h * 0.6], fill=p.paper + (255,))
        _text_marks(d, (w * 0.15, h * 0.25, w * 0.85, h * 0.6), p.ink, rng)
    else:
        _text_marks(d, (w * 0.2, h * 0.2, w * 0.8, h * 0.6), shade(p.main, 1.6), rng)


def _draw_tape(d, w, h, p: Paint, rng) -> None:
    d.ellipse([0, 0, w - 1, h - 1], fill=p.main + (255,))
    d.ellipse([w * 0.28, h * 0.28, w * 0.72, h * 0.72], fill=(150, 120, 80, 255))
    d.ellipse([w * 0.34, h * 0.34, w * 0.66, h * 0.66], fill=(0, 0, 0, 0))


def _draw_marker(d, w, h, p: Paint, rng) -> None:
    d.rounded_rectangle([0, h * 0.05, w - 1, h - 1], radius=w * 0.4, fill=p.main + (255,))
    cap = p.second if p.two_tone else shade(p.main, 0.7)
    d.rounded_rectangle([0, 0, w - 1, h * 0.3], radius=w * 0.4, fill=cap + (255,))
    d.rectangle([w * 0.35, h * 0.32, w * 0.65, h * 0.8], fill=p.paper + (255,))


def _draw_remote_control(d, w, h, p: Paint, rng) -> None:
    d.rounded_rectangle([0, 0, w - 1, h - 1], radius=w * 0.25, fill=p.main + (255,))
    accent = p.second if p.two_tone else shade(p.main, 1.5)
    d.ellipse([w * 0.3, h * 0.06, w * 0.7, h * 0.06 + w * 0.4], fill=accent + (255,))
    for r in range(5):
        for c in range(3):
            x, y = w * (0.22 + 0.28 * c), h * (0.35 + 0.11 * r)
            d.ellipse([x - w * 0.07, y - w * 0.07, x + w * 0.07, y + w * 0.07], fill=shade(p.main, 1.7) + (255,))


def _draw_notebook(d, w, h, p: Paint, rng) -> None:
    d.rectangle([0, 0, w - 1, h - 1], fill=p.main + (255,), outline=shade(p.main, 0.7) + (255,), width=1)
    if p.two_tone:
        d.rectangle([0, h * 0.7, w - 1, h - 1], fill=p.second + (255,))
    for k in range(8):
        y = h * (0.06 + 0.12 * k)
        d.ellipse([w * 0.03, y, w * 0.11, y + h * 0.05], outline=(90, 90, 96, 255), width=1)
    if p.label:
        d.rectangle([w * 0.3, h * 0.15, w * 0.85, h * 0.32], fill=p.paper + (255,))
        _text_marks(d, (w * 0.3, h * 0.15, w * 0.85, h * 0.32), p.ink, rng)


def _draw_toothbrush(d, w, h, p: Paint, rng) -> None:
    d.rounded_rectangle([w * 0.15, h * 0.2, w * 0.85, h - 1], radius=w * 0.35, fill=p.main + (255,))
    head = p.second if p.two_tone else (245, 245, 245)
    d.rounded_rectangle([0, 0, w - 1, h * 0.24], radius=w * 0.3, fill=head + (255,))
    d.rectangle([w * 0.35, h * 0.5, w * 0.65, h * 0.75], fill=shade(p.main, 1.4) + (255,))


def _draw_scissors(d, w, h, p: Paint, rng) -> None:
    blade = p.second if p.two_tone else p.metal
    d.polygon([(w * 0.5, 0), (w * 0.62, h * 0.55), (w * 0.38, h * 0.55)], fill=blade + (255,))
    t = max(2, int(w * 0.14))
    for x0 in (0, w * 0.52):
        d.ellipse([x0, h * 0.55, x0 + w * 0.48, h - 1], outline=p.main + (255,), width=t)


def _draw_toy_car(d, w, h, p: Paint, rng) -> None:
    for y in (0.12, 0.72):
        for x in (-0.04, 0.8):
            d.rounded_rectangle([w * max(x, 0), h * y, w * min(x + 0.24, 1) - 1, h * (y + 0.16)], radius=2,
                                fill=(30, 30, 32, 255))
    d.rounded_rectangle([w * 0.06, 0, w * 0.94, h - 1], radius=w * 0.25, fill=p.main + (255,))
    glass = p.second if p.two_tone else (150, 190, 215)
    d.rounded_rectangle([w * 0.18, h * 0.3, w * 0.82, h * 0.62], radius=w * 0.1, fill=glass + (255,))


def _draw_teddy_bear(d, w, h, p: Paint, rng) -> None:
    fill = p.main + (255,)
    for x in (0.02, 0.62):
        d.ellipse([w * x, 0, w * (x + 0.36), h * 0.26], fill=fill)
    d.ellipse([w * 0.12, h * 0.05, w * 0.88, h * 0.5], fill=fill)
    d.ellipse([w * 0.08, h * 0.38, w * 0.92, h - 1], fill=fill)
    belly = p.second if p.two_tone else shade(p.main, 1.35)
    d.ellipse([w * 0.3, h * 0.55, w * 0.7, h * 0.9], fill=belly + (255,))
    d.ellipse([w * 0.42, h * 0.28, w * 0.58, h * 0.38], fill=(25, 25, 25, 255))


def _draw_sock(d, w, h, p: Paint, rng) -> None:
    fill = p.main + (255,)
    d.rounded_rectangle([0, 0, w * 0.62, h * 0.85], radius=w * 0.2, fill=fill)
    d.rounded_rectangle([0, h * 0.62, w - 1, h - 1], radius=w * 0.2, fill=fill)
    cuff = p.second if p.two_tone else shade(p.main, 0.8)
    d.rectangle([0, 0, w * 0.62, h * 0.12], fill=cuff + (255,))


def _draw_towel(d, w, h, p: Paint, rng) -> None:
    d.rectangle([0, h * 0.04, w - 1, h * 0.96], fill=p.main + (255,))
    for y in (0.0, 0.96):
        for k in range(10):
            x = w * (k + 0.5) / 10
            d.line([(x, h * y), (x, h * (y + 0.04))], fill=shade(p.main, 0.8) + (255,), width=1)
    band = p.second if p.two_tone else shade(p.main, 0.85)
    d.rectangle([0, h * 0.8, w - 1, h * 0.86], fill=band + (255,))


def _draw_spoon(d, w, h, p: Paint, rng) -> None:
    d.ellipse([0, 0, w - 1, h * 0.36], fill=p.main + (255,))
    d.rounded_rectangle([w * 0.36, h * 0.3, w * 0.64, h - 1], radius=w * 0.14, fill=p.main + (255,))
    d.ellipse([w * 0.15, h * 0.05, w * 0.85, h * 0.3], fill=shade(p.main, 0.85) + (255,))


def _draw_battery(d, w, h, p: Paint, rng) -> None:
    d.rectangle([w * 0.32, 0, w * 0.68, h * 0.06], fill=p.metal + (255,))
    d.rounded_rectangle([0, h * 0.05, w - 1, h - 1], radius=w * 0.15, fill=p.main + (255,))
    if p.two_tone:
        d.rectangle([0, h * 0.05, w - 1, h * 0.3], fill=p.second + (255,))
    if p.label:
        _text_marks(d, (w * 0.1, h * 0.45, w * 0.9, h * 0.8), p.paper, rng)


def paint_pattern(img: Image.Image, main: RGB, second: RGB, pattern: str, rng: np.random.Generator) -> Image.Image:
    """Stripes, dots or checks in ``second`` over the pixels drawn in ``main`` (the body of the object)."""
    arr = np.asarray(img).copy()
    h, w = arr.shape[:2]
    body = (np.abs(arr[..., :3].astype(np.int32) - np.array(main)).sum(-1) < 24) & (arr[..., 3] > 0)
    yy, xx = np.mgrid[0:h, 0:w]
    period = max(6, int(min(w, h) * rng.uniform(0.18, 0.3)))
    if pattern == "striped":
        on = ((yy + xx * rng.uniform(-0.5, 0.5)) // (period / 2)).astype(int) % 2 == 0
    elif pattern == "checked":
        on = ((yy // period) + (xx // period)) % 2 == 0
    else:
        cy, cx = (yy % period) - period / 2, (xx % period) - period / 2
        on = cy * cy + cx * cx < (period * 0.28) ** 2
    sel = body & on
    arr[sel, :3] = np.array(second, dtype=np.uint8)
    return Image.fromarray(arr, "RGBA")


def paint_shine(img: Image.Image, rng: np.random.Generator) -> Image.Image:
    """A bright specular streak: a metal surface that reads silver, or white where the light catches it."""
    arr = np.asarray(img).astype(np.float32)
    h, w = arr.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    c = rng.uniform(0.3, 0.7)
    streak = np.exp(-(((xx / max(w - 1, 1)) - c) ** 2) / (2 * rng.uniform(0.06, 0.14) ** 2))
    arr[..., :3] += (255 - arr[..., :3]) * (0.85 * streak)[..., None]
    return Image.fromarray(np.clip(arr, 0, 255).astype(np.uint8), "RGBA")

DRAWERS: dict[str, Callable[..., None]] = {
    "can": _draw_can, "bottle": _draw_bottle, "box": _draw_box, "tube": _draw_tube, "cup": _draw_cup,
    "ball": _draw_ball, "sandal": _draw_sandal, "glove": _draw_glove, "snack bag": _draw_snack_bag,
    "jar": _draw_jar, "tissue box": _draw_tissue_box, "spray bottle": _draw_spray_bottle,
    "sponge": _draw_sponge, "plastic wrap": _draw_plastic_wrap, "tape": _draw_tape, "marker": _draw_marker,
    "remote control": _draw_remote_control, "notebook": _draw_notebook, "toothbrush": _draw_toothbrush,
    "scissors": _draw_scissors, "toy car": _draw_toy_car, "teddy bear": _draw_teddy_bear, "sock": _draw_sock,
    "towel": _draw_towel, "spoon": _draw_spoon, "battery": _draw_battery,
}
assert set(DRAWERS) == set(CATEGORIES)


def render_sprite(rng: np.random.Generator, spec: ObjectSpec, light: tuple[float, float]) -> Image.Image:
    """The object's RGBA sprite at 1x, rotated, with directional shading (light direction ``light``)."""
    ss = SUPERSAMPLE
    w = max(4, int(round(spec.width * ss)))
    h = max(4, int(round(spec.length * ss)))
    cat = CATEGORIES[spec.category]
    main = jitter_colour(rng, PALETTE[spec.colours[0]])
    second_name = spec.colours[1] if len(spec.colours) > 1 else weighted_choice(rng, cat.second)
    paint = Paint(main=main, second=jitter_colour(rng, PALETTE[second_name]),
                  two_tone=len(spec.colours) > 1 and spec.pattern is None, label=spec.label)
    img = Image.new("RGBA", (w, h), (0, 0, 0, 0))
    DRAWERS[spec.category](ImageDraw.Draw(img), w, h, paint, rng)
    if spec.pattern is not None:
        img = paint_pattern(img, paint.main, paint.second, spec.pattern, rng)
    if spec.shiny:
        img = paint_shine(img, rng)
    img = img.rotate(spec.angle, resample=Image.BICUBIC, expand=True)
    pad_w, pad_h = (-img.width) % ss, (-img.height) % ss
    if pad_w or pad_h:
        canvas = Image.new("RGBA", (img.width + pad_w, img.height + pad_h), (0, 0, 0, 0))
        canvas.paste(img, (0, 0))
        img = canvas
    img = img.reduce(ss)
    arr = np.asarray(img).astype(np.float32)
    hh, ww = arr.shape[:2]
    yy, xx = np.mgrid[0:hh, 0:ww].astype(np.float32)
    ramp = ((xx / max(ww - 1, 1) - 0.5) * light[0] + (yy / max(hh - 1, 1) - 0.5) * light[1])
    arr[..., :3] *= (1.0 - 0.16 * ramp)[..., None]
    return Image.fromarray(np.clip(arr, 0, 255).astype(np.uint8), "RGBA")
