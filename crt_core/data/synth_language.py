"""Instruction writing for the synthetic PFN-PIC (DESIGN section 4).

Each object gets about three instructions, each written by a different simulated annotator
(:data:`STYLES`): an annotator has habits (favourite verbs and frames, "top" or "upper", "box" or "bin",
articles dropped, capitals and full stops, how often the source bin is named, how it disambiguates).

What an instruction says is always computed from the scene, so it is true of the rendered image:

- the destination phrase names ``dest_box`` (unless the "missing destination" noise drops it);
- the target phrase names the category (with synonyms) and its colour words;
- when another object shares the plain description (colour + category), a **spatial referring expression**
  picks the target out: the source bin when the look-alikes lie in other bins ("the red can in the top left
  box"), its position among the look-alikes in its bin ("the left red can in the bottom right box", "there are
  two red cans in the bottom right box, move the one on the left ..."), its position among all look-alikes
  ("the leftmost red can"), or a distinctive neighbour ("the red can next to the yellow bottle"). Each is only
  offered when it holds with a margin (:func:`referring_options`).

Noise, applied independently per instruction at the rates of :data:`NOISE_RATES` (low, as in the real data,
where each of these occurs): a typo in one word, the destination left out, a wrong colour word, and redundancy
(a doubled word or a restated phrase). Which noise was applied is recorded per instruction.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .records import DEST_CODES, BBox
from .synth_lexicon import (BIN_TEMPLATES, CATEGORY_WORDS, COLOUR_ALIASES, CONTAINER_NOUNS, CORNER_TEMPLATES,
                            FILLER_AFTER, FILLER_BEFORE, FRAMES, FROM_FRAMES, FUNCTION_WORDS, LABEL_PHRASES,
                            MATERIALS, PATTERN_WITH, PATTERN_WORDS, PLURALS, SHAPE_WORDS, SHINE_WORDS, SIZE_WORDS,
                            THING_WORDS)
from .synth_objects import CATEGORIES, COLOURS

# Noise on references of ambiguous targets: P(no spatial expression at all) and, of the spatial expressions
# used, P(one that is false: the opposite direction or another bin).
AMBIGUITY_NOISE: dict[str, float] = {"no_disambiguation": 0.2, "wrong_spatial": 0.06}
# How many instructions an object gets (PFN-PIC: 71,701 / 25,500 = 2.8 in en.train, 898 / 353 = 2.5 in en.validation).
INSTRUCTIONS_PER_OBJECT: dict[int, float] = {2: 0.25, 3: 0.6, 4: 0.15}

# Margins that make a spatial expression unmistakable (fractions of the target's smaller box side / radii).
POSITION_MARGIN = 0.35          # the target's centre must beat every look-alike's by this much along the axis
NEIGHBOUR_REACH = 1.25          # centre distance <= this x (r_target + r_neighbour), r = half box diagonal
NEIGHBOUR_EXCLUSIVITY = 1.6     # every look-alike is at least this many times farther from the neighbour
DIRECTIONAL_RATIO = 2.0         # "to the left of" only when |dx| >= 2 |dy| (and likewise for above/below)

NUMBER_WORDS = {2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}
VERTICAL = {"t": ("top", "upper"), "b": ("bottom", "lower")}
HORIZONTAL = {"l": "left", "r": "right"}
ADJ_OF_TWO = {"left": ("left",), "right": ("right",), "top": ("upper", "top"), "bottom": ("lower", "bottom")}
ADJ_OF_MANY = {"left": ("leftmost",), "right": ("rightmost",), "top": ("topmost", "uppermost"),
               "bottom": ("bottommost", "lowest")}
SIDE_PHRASE = {"left": "on the left", "right": "on the right", "top": "at the top", "bottom": "at the bottom"}
DIRECTIONAL_WORDS = {"left": "to the left of", "right": "to the right of", "above": "above", "below": "below"}

@dataclass(frozen=True)
class AnnotatorStyle:
    """One simulated annotator's habits (drawn from an archetype: terse, plain, verbose, polite, redundant or
    misspelling-prone)."""

    id: str
    archetype: str
    frames: dict[str, float]
    upper_word: float               # P("upper"/"lower") rather than "top"/"bottom"
    templates: dict[str, float]     # destination / source-bin phrasings (BIN_TEMPLATES keys)
    nouns: dict[str, float]         # container words
    corner: float                   # P(a corner phrasing for a destination)
    article_drop: float             # P(dropping each "the")
    capitalise: bool
    period: bool
    source_prob: float              # P(naming the source bin of an unambiguous target)
    from_form: float                # P("from the top left box") rather than "in the top left box"
    description: dict[str, float]   # how an unambiguous target is named: full | category | colour | colour_shape | shape
    attribute: float                # P(mentioning each visible attribute: size, pattern, shine, label, material)
    alias: float                    # P(a colour alias: "navy", "crimson")
    short_colour: float             # P(only the main colour of a two-tone object)
    synonym_temperature: float      # < 1 sticks to the commonest word, > 1 spreads over synonyms
    spatial: dict[str, float]       # preference over referring kinds
    relations: dict[str, float]     # non-directional neighbour words
    directional: float              # P(a directional relation when one holds)
    relative_clause: float          # P("that is next to ...")
    count_form: float               # P("there are two red cans in ..., move the one on the left ...")
    extra_relation: float           # P(an unneeded neighbour relation on an unambiguous target)
    polite: float                   # P(a filler before the sentence: "please", "could you")
    thanks: float                   # P(a filler after it: "thanks", "please")
    verbose: float                  # P(an extra clause about the target)
    typo_rate: float                # P(a typo); misspelling-prone annotators make more, sometimes two
    redundancy: float               # P(a doubled word or restated phrase)
    colour_suffix: float = 0.0      # P("red colored")


ARCHETYPES = ("terse", "plain", "plain", "verbose", "polite", "redundant", "misspelling-prone")
N_STYLES = 28
STYLE_SEED = 2021


def _subset(rng: np.random.Generator, weights: dict[str, float], k: int, keep: tuple[str, ...] = ()) -> dict[str, float]:
    """``k`` entries of ``weights`` drawn by weight (plus ``keep``), re-weighted Zipf-like by a random order."""
    names = list(weights)
    p = np.array([weights[n] for n in names], dtype=np.float64)
    k = min(k, len(names))
    chosen = [names[i] for i in rng.choice(len(names), size=k, replace=False, p=p / p.sum())]
    chosen += [n for n in keep if n not in chosen]
    return {n: weights[n] * float(rng.uniform(0.3, 3.0)) for n in chosen}


def make_style(rng: np.random.Generator, sid: str, archetype: str) -> AnnotatorStyle:
    u = lambda a, b: float(rng.uniform(a, b))  # noqa: E731
    terse, verbose = archetype == "terse", archetype == "verbose"
    frames = _subset(rng, dict.fromkeys(FRAMES, 1.0) | {"move": 6, "put": 4, "place": 2, "pick_put": 3,
                                                        "take": 2, "grab_move": 1.5}, int(rng.integers(3, 9)))
    desc = {"full": u(3, 8), "category": u(0.2, 1.5), "colour": u(0.2, 1.5) * (2 if terse else 1),
            "colour_shape": u(0.1, 1.0), "shape": u(0.05, 0.6)}
    return AnnotatorStyle(
        id=sid, archetype=archetype, frames=frames, upper_word=u(0, 0.8),
        templates=_subset(rng, BIN_TEMPLATES, int(rng.integers(3, 8)), keep=("the {V} {H} {N}",)),
        nouns=_subset(rng, CONTAINER_NOUNS, int(rng.integers(1, 5)), keep=("box",) if rng.random() < .6 else ()),
        corner=u(0, 0.3), article_drop=u(0.5, 0.95) if terse else (u(0, 0.1) if rng.random() < .3 else 0.0),
        capitalise=bool(rng.random() < 0.5), period=bool(rng.random() < 0.4),
        source_prob=u(0.05, 0.45), from_form=u(0, 0.9), description=desc,
        attribute=u(0.3, 0.7) if verbose else u(0.02, 0.25), alias=u(0, 0.35), short_colour=u(0.05, 0.4),
        synonym_temperature=u(0.5, 2.2), spatial=_subset(rng, {"neighbour": 3, "position": 2, "extreme": 2,
                                                             "bin": 2}, 4),
        relations=_subset(rng, {"next to": 5, "near": 2, "beside": 2, "close to": 1.5, "by": 1, "alongside": .3,
                                "nearby": .2, "adjacent to": .3, "right by": .3, "beside of": .05}, 3),
        directional=u(0.2, 0.7), relative_clause=u(0, 0.5), count_form=u(0, 0.4),
        extra_relation=u(0.05, 0.2) if verbose else u(0, 0.05),
        polite=u(0.5, 0.95) if archetype == "polite" else u(0, 0.12),
        thanks=u(0.3, 0.7) if archetype == "polite" else u(0, 0.05),
        verbose=u(0.3, 0.6) if verbose else u(0, 0.05),
        typo_rate=u(0.5, 0.75) if archetype == "misspelling-prone" else u(0.0, 0.05),
        redundancy=u(0.2, 0.4) if archetype == "redundant" else u(0, 0.03),
        colour_suffix=u(0, 0.3) if rng.random() < 0.3 else 0.0)


def make_styles(n: int = N_STYLES, seed: int = STYLE_SEED) -> tuple[AnnotatorStyle, ...]:
    """The fixed pool of annotators (the same for every dataset and seed)."""
    rng = np.random.default_rng(seed)
    return tuple(make_style(rng, f"A{k:02d}", ARCHETYPES[k % len(ARCHETYPES)]) for k in range(n))


STYLES: tuple[AnnotatorStyle, ...] = make_styles()
STYLE_BY_ID = {s.id: s for s in STYLES}
# Per-instruction noise probabilities (each drawn independently); typo and redundancy are the annotator pool's
# mean rates (misspelling-prone and redundant annotators make most of them).
NOISE_RATES: dict[str, float] = {"typo": round(float(np.mean([s.typo_rate for s in STYLES])), 4),
                                 "missing_destination": 0.02, "wrong_colour": 0.02,
                                 "redundancy": round(float(np.mean([s.redundancy for s in STYLES])), 4)}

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
def _pick(rng: np.random.Generator, weights: dict[str, float], temperature: float = 1.0) -> str:
    names = list(weights)
    p = np.array([weights[n] for n in names], dtype=np.float64) ** (1.0 / temperature)
    return names[int(rng.choice(len(names), p=p / p.sum()))]


def pluralise(word: str) -> str:
    if word in PLURALS:
        return PLURALS[word]
    if " of " in word:
        head, rest = word.split(" of ", 1)
        return pluralise(head) + " of " + rest
    if word.endswith(("s", "x", "ch", "sh")):
        return word + "es"
    return word + "s"


def bin_phrase(rng: np.random.Generator, style: AnnotatorStyle, code: str, allow_corner: bool = True,
               corner: float | None = None) -> str:
    """"the top right box", "the upper-left bin", "the basket at the bottom right", "the lower left corner"."""
    v = VERTICAL[code[0]][1 if rng.random() < style.upper_word else 0]
    h = HORIZONTAL[code[1]]
    noun = _pick(rng, style.nouns)
    if allow_corner and rng.random() < (style.corner if corner is None else corner):
        tpl = _pick(rng, CORNER_TEMPLATES)
    else:
        tpl = _pick(rng, style.templates)
    if "most" in tpl and v in ("upper", "lower"):
        tpl = "the {V} {H} {N}"
    return tpl.format(V=v, H=h, N=noun)


def colour_word(rng: np.random.Generator, style: AnnotatorStyle, colour: str) -> str:
    if rng.random() < style.alias:
        return _pick(rng, COLOUR_ALIASES[colour])
    return colour


def matches(items: list[SceneItem], said: dict[str, Any]) -> list[int]:
    """The objects a description fits: category, colour words, shape, size, pattern, shine and label said."""
    out = []
    for j, o in enumerate(items):
        if said.get("category") not in (None, o.category):
            continue
        if not set(said.get("colours", ())) <= set(o.colours):
            continue
        if said.get("shape") is not None and said["shape"] not in CATEGORIES[o.category].shape:
            continue
        if said.get("size") is not None and said["size"] != o.size:
            continue
        if said.get("pattern") is not None and said["pattern"] != o.pattern:
            continue
        if said.get("shiny") and not o.shiny:
            continue
        if said.get("label") and not o.label:
            continue
        out.append(j)
    return out


class Writer:
    """Writes the instructions of one scene; ``items`` are its objects in file order."""

    def __init__(self, items: list[SceneItem], rng: np.random.Generator):
        self.items = items
        self.rng = rng

    # -- noun phrases
    def describe(self, style: AnnotatorStyle, i: int, mode: str = "full", wrong: str | None = None
                 ) -> tuple[str, dict[str, Any], str, str]:
        """("the small striped red and white box", what was said, colour phrase, how much colour)."""
        o, rng = self.items[i], self.rng
        cat = CATEGORIES[o.category]
        said: dict[str, Any] = {"mode": mode}
        pre: list[str] = []
        post: list[str] = []
        colours = list(o.colours) if wrong is None else [wrong]
        amount = "full" if wrong is None else "wrong"
        if mode in ("category", "shape"):
            colours, amount = [], "none"
        elif wrong is None and len(colours) == 2 and rng.random() < style.short_colour and o.pattern is None:
            colours, amount = colours[:1], "main"
        elif mode in ("colour", "colour_shape") and len(colours) == 2 and rng.random() < 0.5:
            colours, amount = colours[:1], "main"
        if mode != "shape" and o.size and rng.random() < style.attribute * 2:
            pre.append(_pick(rng, SIZE_WORDS[o.size]))
            said["size"] = o.size
        if o.shiny and wrong is None and rng.random() < style.attribute * 2:
            pre.append(_pick(rng, SHINE_WORDS))
            said["shiny"] = True
        words = []
        seen_white = wrong is None and o.shiny and colours[:1] == ["silver"] and rng.random() < 0.25
        for c in colours:
            words.append("white" if (seen_white and c == "silver") else colour_word(rng, style, c))
        colour_text = ""
        if o.pattern is not None and len(colours) == 2 and rng.random() < max(0.5, style.attribute):
            said["pattern"] = o.pattern
            if rng.random() < 0.5:
                pre.append(_pick(rng, PATTERN_WORDS[o.pattern]))
                colour_text = " and ".join(words)
            else:
                colour_text = words[0]
                phrase = _pick(rng, PATTERN_WITH[o.pattern])
                post.append(phrase.format(c=words[1]))
                if "{c}" not in phrase:             # "with stripes": the second colour goes unsaid
                    colours = colours[:1]
                    amount = "main" if amount == "full" else amount
        elif words:
            if len(words) == 2 and rng.random() < 0.2:
                words.reverse()
            colour_text = " and ".join(words)
            if len(words) == 1 and rng.random() < style.colour_suffix:
                colour_text += " colored"
        if colour_text:
            pre.append(colour_text)
        said["colours"] = [c for c in o.colours if c in colours] if wrong is None else []
        if mode in ("colour_shape", "shape"):
            shape = cat.shape[int(rng.integers(len(cat.shape)))]
            pre.append(_pick(rng, SHAPE_WORDS[shape]))
            said["shape"] = shape
        if mode in ("full", "category"):
            if o.category in FUNCTION_WORDS and rng.random() < style.attribute * 0.5:
                pre.append(_pick(rng, FUNCTION_WORDS[o.category]))
            if rng.random() < style.attribute * 0.5:
                mats = MATERIALS[o.category]
                pre.append(mats[int(rng.integers(len(mats)))])
            noun = _pick(rng, CATEGORY_WORDS[o.category], style.synonym_temperature)
            said["category"] = o.category
        else:
            noun = _pick(rng, THING_WORDS)
        if o.label and rng.random() < style.attribute:
            post.append(_pick(rng, LABEL_PHRASES))
            said["label"] = True
        if seen_white:
            amount = "seen_white"
        text = " ".join(["the", *pre, noun, *post])
        return text, said, colour_text, amount

    # -- one instruction
    def instruction(self, style: AnnotatorStyle, i: int, dest: str, options: list[RefOption],
                    noise: list[str]) -> tuple[str, dict[str, Any]]:
        rng, o = self.rng, self.items[i]
        wrong = None
        if "wrong_colour" in noise:
            wrong = str(rng.choice([c for c in COLOURS if c not in o.colours]))
        if options and rng.random() < AMBIGUITY_NOISE["no_disambiguation"]:
            noise = noise + ["no_disambiguation"]
            options = []
            mode = "full"
        else:
            mode = "full" if options else _pick(rng, style.description)
        target, said, colour, amount = self.describe(style, i, mode, wrong)
        ref: RefOption | None = None
        if options:
            kinds = {op.kind for op in options}
            kind = _pick(rng, {k: w for k, w in style.spatial.items() if k in kinds} or dict.fromkeys(kinds, 1.0))
            choices = [op for op in options if op.kind == kind]
            ref = choices[int(rng.integers(len(choices)))]
            if rng.random() < AMBIGUITY_NOISE["wrong_spatial"]:
                flipped = wrong_reference(rng, ref)
                if flipped is not None:
                    ref = flipped
                    noise = noise + ["wrong_spatial"]
        elif "no_disambiguation" not in noise and rng.random() < style.extra_relation:
            nb = find_neighbour(self.items, i, [])
            if nb is not None:
                ref = RefOption("neighbour", {"neighbour": nb[0], "direction": nb[1]})
        source_location = False
        src_from = None                 # "from the top left box" goes into the frame
        prefix = ""
        if ref is None and rng.random() < style.source_prob:
            ref_src = bin_phrase(rng, style, o.bin, allow_corner=False)
            source_location = True
            if rng.random() < style.from_form:
                src_from = ref_src
            else:
                target += " in " + ref_src
        elif ref is not None:
            target, prefix, src_from, source_location = self.realise(style, ref, target, colour, i)
        if rng.random() < style.verbose:
            target += self.clause(style, i)
        frame = _pick(rng, style.frames)
        if src_from is not None and frame not in FROM_FRAMES:
            target += " in " + src_from
            src_from = None
        if src_from is not None:
            target += " from " + src_from
        text = self.frame(style, frame, target, dest, drop_destination="missing_destination" in noise)
        if rng.random() < style.polite:
            text = _pick(rng, FILLER_BEFORE) + " " + text
        if rng.random() < style.thanks:
            text += (", " if rng.random() < 0.5 else " ") + _pick(rng, FILLER_AFTER)
        text = prefix + text
        if "redundancy" in noise:
            text = self.redundant(style, text, i, dest, "missing_destination" in noise)
        if style.article_drop:
            words = text.split(" ")
            text = " ".join(w for k, w in enumerate(words)
                            if not (w == "the" and k > 0 and rng.random() < style.article_drop))
        if "typo" in noise:
            text = typo(rng, text)
            if style.archetype == "misspelling-prone" and rng.random() < 0.3:
                text = typo(rng, text)
        if style.capitalise:
            text = text[0].upper() + text[1:]
        if style.period:
            text += "."
        fits = matches(self.items, {k: v for k, v in said.items() if k != "mode"}) if wrong is None else []
        unique = (len(fits) == 1 or (ref is not None and "wrong_spatial" not in noise and len(options) > 0
                                     and set(fits) <= {i, *lookalikes(self.items, i)})) and wrong is None
        meta = {"style": style.id, "archetype": style.archetype, "spatial": ref.kind if ref is not None else None,
                "referring": dict(ref.detail) if ref is not None else None, "source_location": source_location,
                "colour": amount, "description": said["mode"],
                "attributes": sorted(k for k in said if k not in ("mode", "colours") and said[k]),
                "matching_objects": len(fits), "unique": bool(unique), "noise": list(noise)}
        return text, meta

    def clause(self, style: AnnotatorStyle, i: int) -> str:
        """A verbose annotator's extra words about the target (all true of it)."""
        rng, o = self.rng, self.items[i]
        form = int(rng.integers(4))
        if form == 0:
            return ", which is " + " and ".join(o.colours) + ","
        if form == 1:
            return ", the " + _pick(rng, CATEGORY_WORDS[o.category], 2.0) + ","
        if form == 2:
            shape = CATEGORIES[o.category].shape[0]
            return " that looks " + _pick(rng, SHAPE_WORDS[shape])
        return " lying there"

    def realise(self, style: AnnotatorStyle, ref: RefOption, target: str, colour: str,
                i: int) -> tuple[str, str, str | None, bool]:
        """Add the referring expression to the target phrase; returns (target, prefix, from-phrase, names_bin)."""
        rng, d = self.rng, ref.detail
        noun = target.split(" ", 1)[1]         # drop "the"
        bare = noun[len(colour) + 1:] if colour and noun.startswith(colour + " ") else noun
        if ref.kind == "bin":
            src = bin_phrase(rng, style, d["bin"], allow_corner=False)
            if rng.random() < style.from_form:
                return target, "", src, True
            return f"{target} in {src}", "", None, True
        if ref.kind == "neighbour":
            other, _, _, _ = self.describe(style, d["neighbour"], "full")
            if d["direction"] is not None and rng.random() < style.directional:
                rel = DIRECTIONAL_WORDS[d["direction"]]
            else:
                rel = _pick(rng, style.relations)
            if rng.random() < style.relative_clause:
                rel = ("that is " if rng.random() < 0.6 else "which is ") + rel
            return f"{target} {rel} {other}", "", None, False
        direction, group = d["direction"], d["group"]
        adj = str(rng.choice(ADJ_OF_TWO[direction] if group == 2 else ADJ_OF_MANY[direction]))
        if ref.kind == "extreme":
            return f"the {adj} {noun}", "", None, False
        src = bin_phrase(rng, style, d["bin"], allow_corner=False)
        if rng.random() < style.count_form and group in NUMBER_WORDS:
            plural = (colour + " " if colour else "") + pluralise(bare.split(" with ")[0])
            prefix = f"there are {NUMBER_WORDS[group]} {plural} in {src}, "
            one = f"the one {SIDE_PHRASE[direction]}" if rng.random() < 0.5 else f"the {adj} one"
            return one, prefix, None, True
        if rng.random() < 0.5:
            return f"the {adj} {noun} in {src}", "", None, True
        return f"{target} {SIDE_PHRASE[direction]} in {src}", "", None, True

    def frame(self, style: AnnotatorStyle, frame: str, target: str, dest: str, drop_destination: bool) -> str:
        with_dest, without = FRAMES[frame]
        if drop_destination:
            return without.format(T=target)
        place = bin_phrase(self.rng, style, dest)
        corner = "corner" in place
        to = "to" if corner or self.rng.random() < 0.8 else "into"
        into = "in" if corner or self.rng.random() < 0.5 else "into"
        return with_dest.format(T=target, D=place, to=to, **{"in": into})

    def redundant(self, style: AnnotatorStyle, text: str, i: int, dest: str, no_dest: bool) -> str:
        """A doubled word, a restated destination or a restated colour."""
        rng = self.rng
        form = int(rng.integers(3))
        if form == 1 and not no_dest:
            return text + ", " + bin_phrase(rng, style, dest)
        if form == 2:
            return text + f", the {' and '.join(self.items[i].colours)} one"
        words = text.split(" ")
        k = int(rng.integers(len(words)))
        return " ".join(words[: k + 1] + [words[k]] + words[k + 1:])


OPPOSITE = {"left": "right", "right": "left", "top": "bottom", "bottom": "top", "above": "below", "below": "above"}


def wrong_reference(rng: np.random.Generator, ref: RefOption) -> RefOption | None:
    """The same kind of expression made false: the opposite direction, or another bin. None when the kind has
    no direction to flip (a neighbour relation without one)."""
    d = dict(ref.detail)
    if ref.kind == "bin":
        d["bin"] = [c for c in DEST_CODES if c != d["bin"]][int(rng.integers(3))]
        return RefOption("bin", d)
    if d.get("direction") is None:
        return None
    d["direction"] = OPPOSITE[d["direction"]]
    return RefOption(ref.kind, d)

def typo(rng: np.random.Generator, text: str) -> str:
    """One keyboard slip in a word of 3+ letters: a swap, a dropped, a doubled or a replaced letter."""
    words = text.split(" ")
    cand = [k for k, w in enumerate(words) if len(w) >= 3 and w.isalpha()]
    if not cand:
        return text
    k = cand[int(rng.integers(len(cand)))]
    w = words[k]
    p = int(rng.integers(1, len(w) - 1))
    op = int(rng.integers(4))
    if op == 0:
        w = w[:p] + w[p + 1] + w[p] + w[p + 2:]
    elif op == 1:
        w = w[:p] + w[p + 1:]
    elif op == 2:
        w = w[:p] + w[p] + w[p:]
    else:
        w = w[:p] + "qwertyuiopasdfghjklzxcvbnm"[int(rng.integers(26))] + w[p + 1:]
    words[k] = w
    return " ".join(words)


def choose_destination(rng: np.random.Generator, source_bin: str) -> str:
    """One of the three other bins, uniformly."""
    others = [c for c in DEST_CODES if c != source_bin]
    return others[int(rng.integers(3))]


def sample_noise(rng: np.random.Generator, style: AnnotatorStyle) -> list[str]:
    rates = {"typo": style.typo_rate, "missing_destination": NOISE_RATES["missing_destination"],
             "wrong_colour": NOISE_RATES["wrong_colour"], "redundancy": style.redundancy}
    return [name for name, rate in rates.items() if rng.random() < rate]


def write_scene_instructions(rng: np.random.Generator, items: list[SceneItem]
                             ) -> list[tuple[str, list[str], list[dict[str, Any]], list[RefOption]]]:
    """For every object: (dest_box, instructions, per-instruction metadata, its referring options)."""
    writer = Writer(items, rng)
    counts = np.array(list(INSTRUCTIONS_PER_OBJECT))
    probs = np.array(list(INSTRUCTIONS_PER_OBJECT.values()))
    out = []
    for i, item in enumerate(items):
        dest = choose_destination(rng, item.bin)
        options = referring_options(items, i)
        k = int(rng.choice(counts, p=probs / probs.sum()))
        styles = [STYLES[s] for s in rng.permutation(len(STYLES))[:k]]
        texts, metas = [], []
        for style in styles:
            text, meta = writer.instruction(style, i, dest, options, sample_noise(rng, style))
            texts.append(text)
            metas.append(meta)
        out.append((dest, texts, metas, options))
    return out


def destination_phrasings() -> int:
    """How many distinct destination phrasings the lexicon can produce (template x container noun)."""
    forms = set()
    for tpl in list(BIN_TEMPLATES) + list(CORNER_TEMPLATES):
        for noun in CONTAINER_NOUNS:
            forms.add(tpl.format(V="V", H="H", N=noun))
    return len(forms)


def language_settings() -> dict[str, Any]:
    """The language generator's stated settings (stored in synthetic_stats.json)."""
    return {"ambiguity_noise_rates": dict(AMBIGUITY_NOISE), "annotators": len(STYLES),
            "archetypes": dict(sorted(Counter(s.archetype for s in STYLES).items())),
            "frames": len(FRAMES), "destination_phrasings": destination_phrasings()}
