"""The simulated annotators of the synthetic PFN-PIC: a fixed pool of crowd workers, each with habits.

An annotator (:class:`AnnotatorStyle`) has favourite verbs and frames, "top" or "upper", "box" or "bin", drops
articles or not, capitalises, names the source bin now and then, disambiguates in its own way, and is more or less
polite, verbose, redundant or misspelling-prone (its archetype). The pool (:data:`STYLES`) is the same for every
dataset and seed; :data:`NOISE_RATES` are its mean per-instruction rates.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crt_core.data.synth_lexicon import BIN_TEMPLATES, CONTAINER_NOUNS, FRAMES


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
    hv_order: float = 0.0           # P(the horizontal word first: "the left top box", "the right-bottom bin")
    source_forms: dict[str, float] | None = None    # how a named source bin is attached (SOURCE_FORMS keys)


# Per-annotator phrasing habits for bins (phrasings, container words) start from the crowd-wide weights raised
# to this power: each annotator has favourites, but the pool as a whole spreads over many phrasings.
HABIT_FLATNESS = 1.0
ARCHETYPES = ("terse", "plain", "plain", "verbose", "polite", "redundant", "misspelling-prone")
N_STYLES = 28
STYLE_SEED = 2021


# How a named source bin joins the target phrase: "the can in the top left box", "the can from the top left box"
# (motion frames only), "the can that is in ...", "the can located in ...", "the can sitting in ...".
SOURCE_FORMS: dict[str, float] = {"in": 6, "from": 4, "that is in": 1, "which is in": .6, "located in": .6,
                                  "sitting in": .5, "lying in": .3, "inside": .4, "currently in": .2}


def _subset(rng: np.random.Generator, weights: dict[str, float], k: int, keep: tuple[str, ...] = (),
            flatness: float = 1.0) -> dict[str, float]:
    """``k`` entries of ``weights`` drawn by weight (plus ``keep``), each re-weighted by the annotator's own
    liking (x 0.3..3). ``flatness`` < 1 flattens the crowd-wide weights first (weight ** flatness): the
    annotator's habits then differ more from the crowd's commonest phrasing."""
    names = list(weights)
    p = np.array([weights[n] for n in names], dtype=np.float64)
    k = min(k, len(names))
    chosen = [names[i] for i in rng.choice(len(names), size=k, replace=False, p=p / p.sum())]
    chosen += [n for n in keep if n not in chosen]
    return {n: weights[n] ** flatness * float(rng.uniform(0.3, 3.0)) for n in chosen}


def make_style(rng: np.random.Generator, sid: str, archetype: str) -> AnnotatorStyle:
    u = lambda a, b: float(rng.uniform(a, b))  # noqa: E731
    terse, verbose = archetype == "terse", archetype == "verbose"
    frames = _subset(rng, dict.fromkeys(FRAMES, 1.0) | {"move": 6, "put": 4, "place": 2, "pick_put": 3,
                                                        "take": 2, "grab_move": 1.5}, int(rng.integers(3, 9)))
    desc = {"full": u(3, 8), "category": u(0.2, 1.5), "colour": u(0.2, 1.5) * (2 if terse else 1),
            "colour_shape": u(0.1, 1.0), "shape": u(0.05, 0.6)}
    return AnnotatorStyle(
        id=sid, archetype=archetype, frames=frames, upper_word=u(0, 0.8),
        templates=_subset(rng, BIN_TEMPLATES, int(rng.integers(3, 8)), keep=("the {V} {H} {N}",),
                          flatness=HABIT_FLATNESS),
        nouns=_subset(rng, CONTAINER_NOUNS, int(rng.integers(1, 5)), keep=("box",) if rng.random() < .6 else (),
                      flatness=HABIT_FLATNESS),
        corner=u(0, 0.3), article_drop=u(0.5, 0.95) if terse else (u(0, 0.1) if rng.random() < .3 else 0.0),
        capitalise=bool(rng.random() < 0.5), period=bool(rng.random() < 0.4),
        source_prob=u(0.0, 0.15), from_form=u(0, 0.9), description=desc,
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
        colour_suffix=u(0, 0.3) if rng.random() < 0.3 else 0.0,
        hv_order=u(0.15, 0.6) if rng.random() < 0.35 else 0.0,
        source_forms=_subset(rng, SOURCE_FORMS, int(rng.integers(2, 6)), keep=("in",)))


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
