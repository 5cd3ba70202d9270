"""Spatial referring expressions that hold in a scene: which objects look alike, and the ways (source bin,
position among look-alikes, extreme position, a distinctive neighbour) that single one of them out with a margin.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from crt_core.data.records import BBox

# Margins that make a spatial expression unmistakable (fractions of the target's smaller box side / radii).
POSITION_MARGIN = 0.35          # the target's centre must beat every look-alike's by this much along the axis
NEIGHBOUR_REACH = 1.25          # centre distance <= this x (r_target + r_neighbour), r = half box diagonal
NEIGHBOUR_EXCLUSIVITY = 1.6     # every look-alike is at least this many times farther from the neighbour
DIRECTIONAL_RATIO = 2.0         # "to the left of" only when |dx| >= 2 |dy| (and likewise for above/below)


@dataclass(frozen=True)
class SceneItem:
    """What the language needs of an object: its kind, colour words, bin and rendered box."""

    category: str
    colours: tuple[str, ...]
    bin: str
    box: BBox
    pattern: str | None = None
    shiny: bool = False
    size: str | None = None
    label: bool = False

    @property
    def key(self) -> tuple[str, frozenset[str]]:
        return (self.category, frozenset(self.colours))

    @property
    def radius(self) -> float:
        return 0.5 * math.hypot(self.box.width, self.box.height)


@dataclass(frozen=True)
class RefOption:
    """A way to single out an object: ``kind`` is bin | position | extreme | neighbour."""

    kind: str
    detail: dict[str, Any] = field(default_factory=dict)


def lookalikes(items: list[SceneItem], i: int) -> list[int]:
    """Indices of the other objects sharing object ``i``'s plain description (colour words + category)."""
    return [j for j, o in enumerate(items) if j != i and o.key == items[i].key]


def extreme_directions(target: SceneItem, others: list[SceneItem]) -> list[tuple[str, float]]:
    """Directions (left/right/top/bottom) in which ``target`` is beyond every one of ``others`` by the margin,
    with the size of the lead (pixels)."""
    if not others:
        return []
    tx, ty = target.box.center
    margin = POSITION_MARGIN * min(target.box.width, target.box.height)
    xs = [o.box.center[0] for o in others]
    ys = [o.box.center[1] for o in others]
    leads = {"left": min(xs) - tx, "right": tx - max(xs), "top": min(ys) - ty, "bottom": ty - max(ys)}
    return [(d, lead) for d, lead in leads.items() if lead > margin]


def find_neighbour(items: list[SceneItem], i: int, looks: list[int]) -> tuple[int, str | None] | None:
    """The nearest distinctive neighbour (unique plain description, same bin) that singles out object ``i``
    among its look-alikes, and the directional relation that holds, if any (left/right/above/below)."""
    t = items[i]
    tx, ty = t.box.center
    counts: dict[tuple[str, frozenset[str]], int] = {}
    for o in items:
        counts[o.key] = counts.get(o.key, 0) + 1
    best: tuple[float, int] | None = None
    for j, o in enumerate(items):
        if j == i or j in looks or counts[o.key] != 1 or o.bin != t.bin:
            continue
        ox, oy = o.box.center
        d = math.hypot(tx - ox, ty - oy)
        if d > NEIGHBOUR_REACH * (t.radius + o.radius):
            continue
        if any(math.hypot(items[k].box.center[0] - ox, items[k].box.center[1] - oy) < NEIGHBOUR_EXCLUSIVITY * d
               for k in looks):
            continue
        if best is None or d < best[0]:
            best = (d, j)
    if best is None:
        return None
    j = best[1]
    dx, dy = tx - items[j].box.center[0], ty - items[j].box.center[1]
    if abs(dx) >= DIRECTIONAL_RATIO * abs(dy):
        return j, ("left" if dx < 0 else "right")
    if abs(dy) >= DIRECTIONAL_RATIO * abs(dx):
        return j, ("above" if dy < 0 else "below")
    return j, None


def referring_options(items: list[SceneItem], i: int) -> list[RefOption]:
    """Every spatial referring expression that singles out object ``i`` (empty when it needs none)."""
    looks = lookalikes(items, i)
    if not looks:
        return []
    t = items[i]
    opts: list[RefOption] = []
    same_bin = [j for j in looks if items[j].bin == t.bin]
    if not same_bin:
        opts.append(RefOption("bin", {"bin": t.bin}))
    else:
        for d, _ in extreme_directions(t, [items[j] for j in same_bin]):
            opts.append(RefOption("position", {"bin": t.bin, "direction": d, "group": len(same_bin) + 1}))
    for d, _ in extreme_directions(t, [items[j] for j in looks]):
        opts.append(RefOption("extreme", {"direction": d, "group": len(looks) + 1}))
    nb = find_neighbour(items, i, looks)
    if nb is not None:
        opts.append(RefOption("neighbour", {"neighbour": nb[0], "direction": nb[1]}))
    return opts


# ----------------------------------------------------------------------------------------------- wording
