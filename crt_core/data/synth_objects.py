"""What the synthetic PFN-PIC's objects are: colours, 26 everyday categories and the visible attributes an
instance can have (docs/design.md §4).

An instance has a category, its colour words (main, or main + second), and attributes a person can see and
name: a **pattern** in the second colour (striped, dotted, checked) or a plain two-tone split, a white
**label** with print marks, a **shiny** metal finish (silver, with a highlight that can make it look white, as in
the paper's failure case), and a **size** relative to its category (the per-instance scale spans 0.6-1.55, so
box size overlaps widely across categories; "small" below 0.8, "large" above 1.25). Each category also has a
**shape** word set (round, rectangular, cylindrical, long ...) that the language may use instead of its name.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crt_core.data.records import BBox

RGB = tuple[int, int, int]

# Colour words and their base RGB; each object jitters its colours a little.
PALETTE: dict[str, RGB] = {
    "red": (196, 32, 38), "blue": (34, 78, 186), "green": (46, 146, 66), "yellow": (238, 198, 36),
    "white": (236, 236, 230), "black": (34, 34, 38), "orange": (236, 118, 28), "pink": (236, 124, 172),
    "purple": (118, 54, 158), "brown": (122, 78, 44), "grey": (128, 130, 134), "silver": (184, 188, 194),
}
COLOURS: tuple[str, ...] = tuple(PALETTE)
PATTERNS: tuple[str, ...] = ("striped", "dotted", "checked")
SCALE_RANGE = (0.6, 1.55)          # per-instance size factor (log-uniform) relative to the category
SMALL_BELOW, LARGE_ABOVE = 0.8, 1.25


@dataclass(frozen=True)
class Category:
    """An object kind: size on the bin paper (fractions of the paper's width), colour distributions, how often it
    is two-tone, patterned, labelled or shiny metal, its shape words and relative frequency."""

    name: str
    length: float                       # along the sprite's vertical axis
    width: float
    colours: dict[str, float]           # colour word -> weight of the main colour
    second: dict[str, float]            # colour word -> weight of the second colour (two-tone objects)
    two_tone: float                     # probability of being two-tone (includes patterned)
    label: float                        # probability of a white label with text marks
    frequency: float = 1.0              # relative frequency in scenes
    shape: tuple[str, ...] = ("rectangular",)
    pattern: float = 0.0                # P(the second colour is a pattern rather than a plain split)
    metal: float = 0.0                  # P(a shiny silver metal finish)


def _c(name, length, width, colours, second, two_tone, label, frequency=1.0, shape=("rectangular",),
       pattern=0.0, metal=0.0) -> Category:
    return Category(name, length, width, colours, second, two_tone, label, frequency, shape, pattern, metal)


W2 = {"white": 3, "red": 1, "blue": 1, "yellow": 1, "black": 1}
CATEGORIES: dict[str, Category] = {c.name: c for c in [
    _c("can", .30, .18, {"red": 4, "blue": 2, "green": 1.5, "yellow": 1, "black": 1, "orange": 1},
       {"white": 3, "silver": 2, "red": 1, "yellow": 1}, .25, .5, 1.3, ("cylindrical", "round"), .2, .3),
    _c("bottle", .42, .15, {"white": 2, "green": 2, "blue": 2, "red": 1.5, "orange": 1, "brown": 1, "yellow": 1},
       {"white": 2, "red": 1, "blue": 1}, .3, .6, 1.2, ("cylindrical", "long")),
    _c("box", .28, .22, {"red": 2, "blue": 2, "white": 2, "green": 1.5, "yellow": 1.5, "orange": 1, "pink": 1,
                         "purple": .7}, {"white": 3, "red": 1, "yellow": 1, "blue": 1}, .4, .5, 1.3,
       ("rectangular", "square"), .45),
    _c("tube", .36, .11, {"white": 3, "blue": 2, "red": 1, "green": 1, "black": 1, "silver": 1},
       {"blue": 2, "red": 1, "white": 1, "green": 1}, .4, .4, 1.0, ("long",), .2),
    _c("cup", .22, .28, {"white": 3, "red": 1.5, "blue": 1.5, "black": 1, "yellow": 1, "pink": 1, "green": 1},
       {"white": 2, "black": 1}, .25, 0.0, 1.0, ("round",), .4),
    _c("ball", .17, .17, {"red": 2, "blue": 1.5, "yellow": 2, "green": 1.5, "orange": 2, "white": 1, "pink": 1,
                          "purple": .7}, {"white": 3, "blue": 1, "red": 1}, .3, 0.0, 1.0, ("round",), .5),
    _c("sandal", .40, .16, {"black": 2, "blue": 2, "pink": 1.5, "red": 1, "brown": 1.5, "green": 1, "yellow": .7},
       {"white": 2, "black": 1, "yellow": 1}, .5, 0.0, 1.0, ("long", "flat")),
    _c("glove", .34, .24, {"white": 2, "yellow": 2, "blue": 1.5, "grey": 1.5, "black": 1, "orange": 1,
                           "green": 1}, {"black": 1, "blue": 1, "red": 1}, .3, 0.0, 1.0, ("flat",), .3),
    _c("snack bag", .32, .24, {"red": 2, "orange": 2, "yellow": 2, "green": 1.5, "blue": 1.5, "purple": 1,
                               "silver": 1}, {"yellow": 1, "white": 2, "red": 1}, .45, .4, 1.1, ("flat",), .3),
    _c("jar", .22, .22, {"brown": 2, "white": 2, "black": 2, "red": 1, "green": 1, "yellow": 1},
       {"white": 2, "yellow": 1, "black": 1}, .35, 0.0, 1.0, ("round", "cylindrical"), .3),
    _c("tissue box", .44, .24, {"white": 3, "blue": 1.5, "pink": 1.5, "yellow": 1, "green": 1, "orange": 1},
       {"blue": 2, "orange": 1, "pink": 1, "green": 1, "white": 2}, .7, 0.0, 1.0, ("rectangular",), .4),
    _c("spray bottle", .40, .16, {"white": 2, "blue": 2, "green": 1.5, "pink": 1, "yellow": 1, "purple": 1},
       {"white": 2, "blue": 1, "red": 1}, .5, .4, 1.0, ("long",)),
    _c("sponge", .22, .15, {"yellow": 3, "blue": 1.5, "pink": 1.5, "green": 1, "orange": 1},
       {"green": 3, "blue": 1, "grey": 1}, .6, 0.0, .8, ("rectangular",), .2),
    _c("plastic wrap", .50, .11, {"red": 2, "blue": 1.5, "green": 1, "white": 1.5, "yellow": 1},
       {"yellow": 2, "white": 2}, .35, .5, .8, ("long", "cylindrical")),
    _c("tape", .18, .18, {"white": 1.5, "brown": 2, "blue": 1, "yellow": 1, "red": 1},
       {"brown": 1, "white": 1}, .0, 0.0, .7, ("round",), 0.0, .2),
    _c("marker", .30, .06, {"black": 3, "red": 2, "blue": 2, "green": 1, "yellow": 1, "orange": 1},
       {"black": 2, "white": 2}, .4, 0.0, .8, ("long", "thin")),
    _c("remote control", .34, .12, {"black": 4, "grey": 2, "white": 1.5, "silver": 1}, {"red": 2, "blue": 1},
       .3, 0.0, .8, ("long", "rectangular")),
    _c("notebook", .36, .27, {"blue": 2, "red": 2, "green": 1.5, "black": 1.5, "yellow": 1, "pink": 1,
                              "purple": 1}, W2, .4, .5, .9, ("rectangular", "flat"), .5),
    _c("toothbrush", .40, .06, {"blue": 2, "green": 2, "pink": 2, "white": 2, "purple": 1, "orange": 1},
       {"white": 3, "blue": 1}, .6, 0.0, .8, ("long", "thin")),
    _c("scissors", .34, .14, {"orange": 2, "black": 2, "red": 1.5, "blue": 1.5, "green": 1},
       {"silver": 1}, 1.0, 0.0, .7, ("long",), 0.0, .0),
    _c("toy car", .26, .14, {"red": 3, "blue": 2, "yellow": 2, "green": 1, "black": 1, "white": 1, "silver": .5},
       {"white": 2, "black": 1, "yellow": 1}, .35, 0.0, .9, ("rectangular",), .3, .15),
    _c("teddy bear", .30, .24, {"brown": 4, "white": 2, "pink": 1.5, "yellow": 1, "grey": 1},
       {"white": 2, "pink": 1}, .2, 0.0, .7, ("round",)),
    _c("sock", .36, .16, {"white": 2, "black": 2, "grey": 1.5, "blue": 1.5, "red": 1, "pink": 1, "green": .7},
       {"white": 2, "red": 1, "blue": 1, "black": 1}, .5, 0.0, .8, ("long", "flat"), .7),
    _c("towel", .34, .26, {"white": 2, "blue": 2, "pink": 1.5, "yellow": 1, "green": 1, "orange": 1, "grey": 1},
       {"white": 2, "blue": 1, "red": 1}, .4, 0.0, .8, ("rectangular", "flat"), .6),
    _c("spoon", .34, .09, {"silver": 4, "white": 1.5, "red": 1, "blue": 1, "green": .7},
       {"white": 1}, .0, 0.0, .7, ("long", "thin"), 0.0, .6),
    _c("battery", .20, .08, {"black": 2, "silver": 2, "red": 1.5, "blue": 1, "green": 1, "yellow": 1},
       {"silver": 2, "black": 1, "yellow": 1}, .55, .3, .7, ("cylindrical", "long"), 0.0, .3),
]}


@dataclass
class ObjectSpec:
    """One object before rendering: what it is, how it looks and where it lies (centre, angle, size in pixels)."""

    category: str
    colours: tuple[str, ...]            # the colour words worth naming: (main,) or (main, second)
    label: bool
    bin: str
    pattern: str | None = None          # one of PATTERNS (second colour), or None
    shiny: bool = False                 # metal finish
    cx: float = 0.0
    cy: float = 0.0
    angle: float = 0.0                  # degrees, counter-clockwise (PIL's convention)
    length: float = 0.0                 # pixels
    width: float = 0.0
    scale: float = 1.0                  # size relative to the category (after any crowding shrink)
    bbox: BBox | None = None            # set by rendering: the extent of the drawn sprite

    @property
    def key(self) -> tuple[str, frozenset[str]]:
        """The plain description (colour words + category); objects sharing it are look-alikes."""
        return (self.category, frozenset(self.colours))

    @property
    def size(self) -> str | None:
        """"small" | "large" relative to the category, or None for an ordinary size."""
        return size_class(self.scale)


def size_class(scale: float) -> str | None:
    return "small" if scale < SMALL_BELOW else "large" if scale > LARGE_ABOVE else None


def weighted_choice(rng: np.random.Generator, weights: dict[str, float], exclude: tuple[str, ...] = ()) -> str:
    names = [n for n in weights if n not in exclude]
    if not names:
        raise ValueError(f"no choice left after excluding {exclude}")
    p = np.array([weights[n] for n in names], dtype=np.float64)
    return names[int(rng.choice(len(names), p=p / p.sum()))]


ObjectType = tuple[str, tuple[str, ...], bool, "str | None", bool]   # category, colours, label, pattern, shiny


def sample_colours(rng: np.random.Generator, cat: Category, exclude_main: tuple[str, ...] = (),
                   shiny: bool = False) -> tuple[str, ...]:
    """Main colour from the category's distribution (silver when shiny); a second colour with the two-tone rate."""
    if shiny and "silver" not in exclude_main:
        main = "silver"
    else:
        pool = cat.colours if any(c not in exclude_main for c in cat.colours) else dict.fromkeys(COLOURS, 1.0)
        main = weighted_choice(rng, pool, exclude_main)
    if rng.random() < cat.two_tone and any(c != main for c in cat.second):
        return (main, weighted_choice(rng, cat.second, (main,)))
    return (main,)


def sample_type(rng: np.random.Generator, cat: Category) -> ObjectType:
    shiny = bool(rng.random() < cat.metal)
    colours = sample_colours(rng, cat, shiny=shiny)
    pattern = None
    if len(colours) > 1 and rng.random() < cat.pattern:
        pattern = PATTERNS[int(rng.integers(len(PATTERNS)))]
    return (cat.name, colours, bool(rng.random() < cat.label), pattern, shiny and colours[0] == "silver")


def sample_object_types(rng: np.random.Generator, n: int, dup_rate: float) -> list[ObjectType]:
    """Types for ``n`` objects. With probability ``dup_rate`` an object copies the type of one drawn before it,
    which makes look-alikes (two red cans) common, as the task needs. A copied type already seen twice is
    picked a quarter as often, and never one seen three times, so look-alike groups stay small."""
    names = list(CATEGORIES)
    freq = np.array([CATEGORIES[c].frequency for c in names])
    out: list[ObjectType] = []
    for _ in range(n):
        if out and rng.random() < dup_rate:
            seen: dict[tuple[str, frozenset[str]], int] = {}
            for t in out:
                seen[(t[0], frozenset(t[1]))] = seen.get((t[0], frozenset(t[1])), 0) + 1
            w = np.array([{1: 1.0, 2: 0.25}.get(seen[(t[0], frozenset(t[1]))], 0.0) for t in out])
            if w.sum() > 0:
                out.append(out[int(rng.choice(len(out), p=w / w.sum()))])
                continue
        out.append(sample_type(rng, CATEGORIES[names[int(rng.choice(len(names), p=freq / freq.sum()))]]))
    return out
