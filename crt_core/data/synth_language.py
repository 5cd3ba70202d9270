"""Instruction writing for the synthetic PFN-PIC (docs/design.md §4).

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

from collections import Counter
from typing import Any

import numpy as np

from crt_core.data.records import DEST_CODES
from crt_core.data.synth_annotators import (ARCHETYPES, N_STYLES, NOISE_RATES, STYLE_BY_ID, STYLE_SEED,  # noqa: F401
                                            STYLES, AnnotatorStyle, make_style, make_styles)
from crt_core.data.synth_lexicon import (CATEGORY_WORDS, COLOUR_ALIASES, CORNER_TEMPLATES, FILLER_AFTER,  # noqa: F401
                                         FILLER_BEFORE, FRAMES, FROM_FRAMES, FUNCTION_WORDS, LABEL_PHRASES, MATERIALS,
                                         PATTERN_WITH, PATTERN_WORDS, PLURALS, SHAPE_WORDS, SHINE_WORDS, SIZE_WORDS,
                                         THING_WORDS, destination_phrasings)
from crt_core.data.synth_objects import CATEGORIES, COLOURS
from crt_core.data.synth_referring import (DIRECTIONAL_RATIO, NEIGHBOUR_EXCLUSIVITY, NEIGHBOUR_REACH,  # noqa: F401
                                           POSITION_MARGIN, RefOption, SceneItem, extreme_directions, find_neighbour,
                                           lookalikes, referring_options)

# Noise on references of ambiguous targets: P(no spatial expression at all) and, of the spatial expressions
# used, P(one that is false: the opposite direction or another bin).
AMBIGUITY_NOISE: dict[str, float] = {"no_disambiguation": 0.2, "wrong_spatial": 0.06}
# How many instructions an object gets (PFN-PIC: 71,701 / 25,500 = 2.8 in en.train, 898 / 353 = 2.5 in en.validation).
INSTRUCTIONS_PER_OBJECT: dict[int, float] = {2: 0.25, 3: 0.6, 4: 0.15}

NUMBER_WORDS = {2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}
VERTICAL = {"t": ("top", "upper"), "b": ("bottom", "lower")}
HORIZONTAL = {"l": "left", "r": "right"}
ADJ_OF_TWO = {"left": ("left",), "right": ("right",), "top": ("upper", "top"), "bottom": ("lower", "bottom")}
ADJ_OF_MANY = {"left": ("leftmost",), "right": ("rightmost",), "top": ("topmost", "uppermost"),
               "bottom": ("bottommost", "lowest")}
SIDE_PHRASE = {"left": "on the left", "right": "on the right", "top": "at the top", "bottom": "at the bottom"}
DIRECTIONAL_WORDS = {"left": "to the left of", "right": "to the right of", "above": "above", "below": "below"}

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
    if "most" not in tpl and "hand" not in tpl and rng.random() < style.hv_order:
        tpl = tpl.replace("{V} {H}", "{H} {V}").replace("{V}-{H}", "{H}-{V}")
    return tpl.format(V=v, H=h, N=noun)


def source_link(rng: np.random.Generator, style: AnnotatorStyle) -> str:
    """The words joining a source bin to the target phrase other than "from": "in", "that is in", "sitting in"."""
    forms = {k: w for k, w in (style.source_forms or {"in": 1.0}).items() if k != "from"}
    return _pick(rng, forms)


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


# What one object looks like to every annotator (annotators of the same object agree on what stands out): a name
# its look suggests, said by P(OBJECT_NAME_AGREEMENT) of its references, its most visible material, and a salience
# factor on how often its visible attributes (size, shine, label, material) get mentioned.
OBJECT_NAME_AGREEMENT = 0.75
SALIENCE_RANGE = (0.5, 3.0)


class Writer:
    """Writes the instructions of one scene; ``items`` are its objects in file order."""

    def __init__(self, items: list[SceneItem], rng: np.random.Generator):
        self.items = items
        self.rng = rng
        self.looks = [self.look(o) for o in items]

    def look(self, o: SceneItem) -> dict[str, Any]:
        rng = self.rng
        mats = MATERIALS[o.category]
        return {"name": _pick(rng, CATEGORY_WORDS[o.category], 1.5), "material": mats[int(rng.integers(len(mats)))],
                "salience": float(rng.uniform(*SALIENCE_RANGE))}

    # -- noun phrases
    def describe(self, style: AnnotatorStyle, i: int, mode: str = "full", wrong: str | None = None
                 ) -> tuple[str, dict[str, Any], str, str]:
        """("the small striped red and white box", what was said, colour phrase, how much colour)."""
        o, rng, look = self.items[i], self.rng, self.looks[i]
        cat = CATEGORIES[o.category]
        attribute = min(0.9, style.attribute * look["salience"])      # P(mentioning a visible attribute)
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
        if mode != "shape" and o.size and rng.random() < attribute * 2:
            pre.append(_pick(rng, SIZE_WORDS[o.size]))
            said["size"] = o.size
        if o.shiny and wrong is None and rng.random() < attribute * 2:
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
            if rng.random() < attribute * 0.5:
                pre.append(look["material"])
            if rng.random() < OBJECT_NAME_AGREEMENT:
                noun = look["name"]
            else:
                noun = _pick(rng, CATEGORY_WORDS[o.category], style.synonym_temperature)
            said["category"] = o.category
        else:
            noun = _pick(rng, THING_WORDS)
        if o.label and rng.random() < attribute:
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
                target += f" {source_link(rng, style)} {ref_src}"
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
        said_wrong = amount == "wrong"          # a wrong colour said ("category"/"shape" descriptions say none)
        fits = matches(self.items, {k: v for k, v in said.items() if k != "mode"}) if not said_wrong else []
        unique = (len(fits) == 1 or (ref is not None and "wrong_spatial" not in noise and len(options) > 0
                                     and set(fits) <= {i, *lookalikes(self.items, i)})) and not said_wrong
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
            return f"{target} {source_link(rng, style)} {src}", "", None, True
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


def language_settings() -> dict[str, Any]:
    """The language generator's stated settings (stored in synthetic_stats.json)."""
    return {"ambiguity_noise_rates": dict(AMBIGUITY_NOISE), "annotators": len(STYLES),
            "archetypes": dict(sorted(Counter(s.archetype for s in STYLES).items())),
            "frames": len(FRAMES), "destination_phrasings": destination_phrasings(),
            "object_name_agreement": OBJECT_NAME_AGREEMENT, "salience_range": list(SALIENCE_RANGE)}
