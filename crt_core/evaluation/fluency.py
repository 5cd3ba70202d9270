"""Fluency of generated sentences: a colour repeated within one object description.

A model that has half-learnt two-colour descriptions writes "the silver and silver scissors", "the yellow and
yellow cup", "the pink and pink one": the same colour word twice in the phrase that describes one object. The
check reads each sentence's object descriptions as :mod:`crt_core.evaluation.identification` does
(:func:`~crt_core.evaluation.identification.object_descriptions`: the target's, then each neighbour's) and takes
the words of each that the colour lexicon of :mod:`crt_core.evaluation.target_check` knows
(:data:`~crt_core.evaluation.target_check.COLOUR_SYNONYMS`). The words are compared as written: "metallic
silver" or "silver steel" name silver twice by the lexicon's aliases, but as a material and a colour, not as a
repeat. A colour shared by two descriptions, as in "the white cup next to the white jar", is two objects of one
colour, not a repeat. A run of colour words whose noun is left out ("pick up the white and white and put it in
..."), which rule 1 of the identification check reads as no description, is a description too, bounded by the
same walk (:func:`~crt_core.evaluation.target_check.colours_before`).

- :func:`description_colour_words`: the colour words of each description of a sentence;
- :func:`repeated_colours`: the colours a sentence repeats within one description;
- :func:`repeated_colour_share`: the share (×100) of sentences with at least one, what
  :func:`crt_core.evaluation.diagnostics.output_diagnostics` records as ``repeated_colour_share``;
- :func:`reference_fluency_scores`: the same share over the references of the predicted objects
  (``reference_repeated_colour_share``), the target to compare a run with.

It reads English words only, so it runs on the real PFN-PIC as well as on synthetic data.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from crt_core.data.records import Scene, ref_key
from crt_core.errors import UnknownKey
from crt_core.evaluation.identification import object_descriptions
from crt_core.evaluation.target_check import COLOUR_SYNONYMS, NOUN_PHRASE_FILLERS, colours_before, tokens_of


def _is_modifier(word: str) -> bool:
    """A word that :func:`~crt_core.evaluation.target_check.colours_before` walks over: a colour word or one of the
    noun phrase's other modifiers ("and", "colored", size, pattern and shine words ...)."""
    return word in COLOUR_SYNONYMS or word in NOUN_PHRASE_FILLERS


def description_colour_words(sentence: str) -> list[list[str]]:
    """The colour words (as written, lower case) of each object description of ``sentence``, in sentence order:
    the noun phrases of :func:`~crt_core.evaluation.identification.object_descriptions`, and each run of colour
    words outside them that no noun ends (its noun left out: "the white and white and put it ..."), bounded by
    :func:`~crt_core.evaluation.target_check.colours_before`'s walk back from its last word."""
    tokens, described = tokens_of(sentence), object_descriptions(sentence)
    spans = [(p0, p1) for _, _, p0, p1 in described]
    covered = {k for p0, p1 in spans for k in range(p0, p1)}
    for end in range(1, len(tokens) + 1):          # ``end``: the first word after a run of modifiers
        if _is_modifier(tokens[end - 1]) and (end == len(tokens) or not _is_modifier(tokens[end])):
            colours, start = colours_before(tokens, end)
            if colours and covered.isdisjoint(range(start, end)):
                spans.append((start, end))
    return [[w for w in tokens[p0:p1] if w in COLOUR_SYNONYMS] for p0, p1 in sorted(spans)]


def repeated_colours(sentence: str) -> list[str]:
    """The colour words that ``sentence`` writes at least twice within one object description
    (:func:`description_colour_words`), in the order of their first mention (a word repeated in two descriptions
    is listed once); empty when none is."""
    found: list[str] = []
    for words in description_colour_words(sentence):
        counts = Counter(words)
        found += [w for w in dict.fromkeys(words) if counts[w] > 1 and w not in found]
    return found


def repeated_colour_share(sentences: Iterable[str]) -> float | None:
    """The share (×100) of ``sentences`` with a colour repeated within one description (:func:`repeated_colours`);
    None for no sentences."""
    flags = [bool(repeated_colours(s)) for s in sentences]
    return 100.0 * sum(flags) / len(flags) if flags else None


def reference_fluency_scores(predictions: Mapping[str, str], scenes: Sequence[Scene]) -> dict[str, Any]:
    """``reference_repeated_colour_share``: :func:`repeated_colour_share` over every reference instruction of the
    objects in ``predictions`` (keyed by ref_key, as a run's predictions are). Keys outside the scenes raise
    :class:`UnknownKey`."""
    by_key = {ref_key(s.image_file, i): o for s in scenes for i, o in enumerate(s.objects)}
    missing = [k for k in predictions if k not in by_key]
    if missing:
        raise UnknownKey(f"predictions for (image, object) keys not in the scenes: {missing[:5]}")
    return {"reference_repeated_colour_share":
            repeated_colour_share(text for key in predictions for text in by_key[key].instructions)}
