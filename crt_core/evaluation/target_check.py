"""Target checks on synthetic data: does a sentence name the right category and colours (docs/design.md §6)?

The synthetic generator records each object's ``category`` and ``colours`` under ``SceneObject.extra
["synthetic"]``. Here a sentence's **target description** is found and compared with that metadata:

1. **Tokens.** Lower case, punctuation except hyphens becomes spaces (``flip-flop`` stays one word).
2. **The target noun.** The *first* mention of a category word (any synonym of
   :data:`crt_core.data.synth_language.CATEGORY_WORDS`, singular or plural, longest match first). The target is
   named before any neighbour ("the red can next to the yellow bottle") or in the count form's plural ("there
   are two red cans in ..., move the one on the left"). A ``box`` right after a location word (``the top right
   box``) or followed by ``at the`` + location is a bin, not the object, and is skipped.
3. **Its colour words.** Walking back from the noun over colour words (:data:`COLOURS`, ``gray`` = ``grey``),
   ``and``, ``colored`` and position adjectives (``left``, ``leftmost`` ...) gives the colours said.
4. **Verdicts.** ``category_ok``: the noun's category is the object's (None when the description names no
   category: "the red thing", "the round object"; the category accuracy counts it as not named). ``colour_ok``: no colour was said that the
   object does not have (leaving a colour out is not wrong: the generator's annotators do it too, when the
   category alone is unique). ``wrong_colours`` lists the offending words, which make an MTE in the error
   analysis; a wrong category is an STE.

Data without metadata (real PFN-PIC) gets ``None`` verdicts, never a guess.
"""
from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

from crt_core.data.records import Scene, ref_key
from crt_core.data.synth_language import ADJ_OF_MANY, ADJ_OF_TWO, CATEGORY_WORDS, pluralise
from crt_core.data.synth_lexicon import (COLOUR_ALIASES, CONTAINER_NOUNS, FUNCTION_WORDS, MATERIALS, PATTERN_WORDS,
                                         SHAPE_WORDS, SHINE_WORDS, SIZE_WORDS, THING_WORDS)
from crt_core.data.synth_scene import COLOURS
from crt_core.errors import UnknownKey


def _words(*tables: Any) -> set[str]:
    """Every single word of the phrases in these lexicon tables (dicts of phrases, or of dicts of phrases)."""
    out: set[str] = set()
    for table in tables:
        for value in table.values() if isinstance(table, Mapping) else table:
            phrases = value if isinstance(value, (Mapping, tuple, list, set)) else [value]
            for phrase in phrases:
                out.update(str(phrase).replace("-", " ").split())
    return out


# Canonical colour of each colour word, aliases included ("navy" → blue; "dark blue" reads as dark + blue).
COLOUR_SYNONYMS: dict[str, str] = {**{c: c for c in COLOURS}, "gray": "grey",
                                   **{a: c for c, aliases in COLOUR_ALIASES.items() for a in aliases
                                      if " " not in a and a != "dark"}}    # "dark" mostly modifies: "dark blue"
BIN_LOCATION_WORDS = {"left", "right", "top", "bottom", "upper", "lower"}
# Nouns the generator uses for a bin ("the lower left container"); a category word among them is a bin there.
BIN_NOUNS = set(CONTAINER_NOUNS) | {pluralise(n) for n in CONTAINER_NOUNS} | {"corner"}
# A description may name no category at all: "the red thing", "the round object", "the small orange one".
GENERIC_NOUNS = set(THING_WORDS) | {"things", "objects", "items"}
# Words after which a one-word category match is a verb or an auxiliary: "slide the ...", "can you ...".
VERB_FOLLOWERS = {"the", "a", "an", "you", "it", "this", "those", "these", "my", "me"}
DETERMINERS = {"the", "a", "an", "that", "this", "those", "these"}
# Words that may sit between the determiner and the noun of the target phrase besides colours.
NOUN_PHRASE_FILLERS = ({"and", "colored", "coloured", "one", "dark", "light", "bright", "pale"}
                       | {w for ws in ADJ_OF_TWO.values() for w in ws} | {w for ws in ADJ_OF_MANY.values() for w in ws}
                       | _words(SIZE_WORDS, PATTERN_WORDS, SHAPE_WORDS, MATERIALS, FUNCTION_WORDS) | set(SHINE_WORDS))


def _category_phrases() -> list[tuple[tuple[str, ...], str]]:
    """Every (token sequence, category) the generator can write, longest first."""
    phrases: dict[tuple[str, ...], str] = {}
    for category, words in CATEGORY_WORDS.items():
        for word in words:
            for form in (word, pluralise(word)):
                phrases.setdefault(tuple(form.split()), category)
    return sorted(phrases.items(), key=lambda kv: -len(kv[0]))


CATEGORY_PHRASES = _category_phrases()
# The same phrases grouped by their first word, each group in CATEGORY_PHRASES' order, so that
# :func:`find_target_noun` tries at each position only the phrases that can start there (the same first match).
PHRASES_BY_FIRST_WORD: dict[str, list[tuple[tuple[str, ...], str]]] = {}
for _phrase, _category in CATEGORY_PHRASES:
    PHRASES_BY_FIRST_WORD.setdefault(_phrase[0], []).append((_phrase, _category))


def tokens_of(sentence: str) -> list[str]:
    """Lower-cased words; punctuation except inner hyphens becomes a space."""
    if not isinstance(sentence, str):
        raise TypeError(f"sentence must be a string, got {type(sentence).__name__}")
    return re.sub(r"[^a-z0-9\- ]+", " ", sentence.lower()).replace(" - ", " ").split()


def _is_location(word: str) -> bool:
    return any(part in BIN_LOCATION_WORDS or part in ("hand", "side", "corner") for part in word.split("-"))


def _is_bin_noun(tokens: list[str], start: int, end: int) -> bool:
    """A container noun used for a bin: after a location word (``top right box``, ``upper-left container``) or
    followed by a preposition and a location within three words (``the tub at the upper left``)."""
    if end - start != 1 or tokens[start] not in BIN_NOUNS:
        return False
    before = tokens[start - 1] if start > 0 else ""
    if _is_location(before):
        return True
    if before in COLOUR_SYNONYMS or before in NOUN_PHRASE_FILLERS:     # "the pink box to the upper right bin"
        return False
    after = tokens[end:end + 4]
    return bool(after) and after[0] in ("at", "in", "on", "to", "located", "which", "that") and \
        any(_is_location(w) for w in after[1:])


def _is_verb(tokens: list[str], start: int, end: int) -> bool:
    """``slide the ...`` or ``can you ...``: a one-word category match used as a verb or an auxiliary (not after
    a determiner or a modifier, and followed by what follows a verb)."""
    before = tokens[start - 1] if start > 0 else ""
    if before in DETERMINERS or before in COLOUR_SYNONYMS or before in NOUN_PHRASE_FILLERS:
        return False
    return end - start == 1 and end < len(tokens) and tokens[end] in VERB_FOLLOWERS


def find_target_noun(tokens: list[str]) -> tuple[int, int, str | None] | None:
    """(start, end, category) of the target's noun: the first category mention that is not a bin or a verb, or
    a generic noun ("thing", "object", "one") before any such mention (category None); None when neither."""
    for start in range(len(tokens)):
        for phrase, category in PHRASES_BY_FIRST_WORD.get(tokens[start], ()):
            end = start + len(phrase)
            if tuple(tokens[start:end]) == phrase and not _is_bin_noun(tokens, start, end) \
                    and not _is_verb(tokens, start, end):
                return start, end, category
        if tokens[start] in GENERIC_NOUNS and start > 0:
            before = tokens[start - 1]
            if tokens[start] == "one":          # "the small orange one", not "the one on the left"
                generic = before in COLOUR_SYNONYMS
            else:
                generic = before in COLOUR_SYNONYMS or before in NOUN_PHRASE_FILLERS or before in ("the", "a", "an")
            if generic:
                return start, start + 1, None
    return None


def colours_before(tokens: list[str], start: int) -> tuple[list[str], int]:
    """The canonical colour words of the noun phrase ending just before ``tokens[start]`` (in sentence order),
    and the index where that phrase's modifiers begin."""
    said: list[str] = []
    k = start - 1
    while k >= 0 and (tokens[k] in COLOUR_SYNONYMS or tokens[k] in NOUN_PHRASE_FILLERS):
        if tokens[k] in COLOUR_SYNONYMS:
            said.append(COLOUR_SYNONYMS[tokens[k]])
        k -= 1
    return list(reversed(said)), k + 1


def synthetic_meta(obj_extra: Mapping[str, Any]) -> dict[str, Any] | None:
    """The generator's metadata of an object (its ``extra``), or None when the data has none."""
    meta = obj_extra.get("synthetic") if isinstance(obj_extra, Mapping) else None
    if not isinstance(meta, Mapping) or "category" not in meta or "colours" not in meta:
        return None
    return dict(meta)


def check_target(sentence: str, meta: Mapping[str, Any] | None) -> dict[str, Any]:
    """Compare the target description of ``sentence`` with an object's synthetic ``meta``
    (``{"category": ..., "colours": [...]}``).

    Returns ``category_named`` (category of the target noun or None), ``colours_named`` (canonical colour words
    said), ``category_ok``, ``colour_ok``, ``both_ok``, ``wrong_colours`` and ``missing_colours``. All verdicts
    are None when ``meta`` is None (no metadata)."""
    tokens = tokens_of(sentence)
    found = find_target_noun(tokens)
    named = found[2] if found else None
    colours, phrase_start = colours_before(tokens, found[0]) if found else ([], 0)
    out: dict[str, Any] = {"category_named": named, "colours_named": colours,
                           "target_phrase": " ".join(tokens[phrase_start:found[1]]) if found else None}
    if meta is None:
        out.update(category_ok=None, colour_ok=None, both_ok=None, wrong_colours=None, missing_colours=None)
        return out
    if "category" not in meta or "colours" not in meta:
        raise KeyError(f"synthetic metadata needs 'category' and 'colours', got keys {sorted(meta)}")
    true_colours = [COLOUR_SYNONYMS.get(c, c) for c in meta["colours"]]
    wrong = [c for c in colours if c not in true_colours]
    category_ok = None if found is not None and named is None else named == meta["category"]   # None: not said
    colour_ok = found is not None and not wrong
    out.update(category_ok=category_ok, colour_ok=colour_ok, both_ok=category_ok is not False and colour_ok,
               wrong_colours=wrong, missing_colours=[c for c in true_colours if c not in colours])
    return out


def object_metadata(scenes: Sequence[Scene]) -> dict[str, dict[str, Any] | None]:
    """ref_key → the object's synthetic metadata (None where the data has none)."""
    return {ref_key(s.image_file, i): synthetic_meta(o.extra) for s in scenes for i, o in enumerate(s.objects)}


def target_check_scores(predictions: Mapping[str, str], scenes: Sequence[Scene]) -> dict[str, Any]:
    """Category, colour and joint accuracy (×100, like the paper's metrics) of generated sentences keyed by
    ref_key (``"12.png#3"``). Every value is None when the scenes carry no synthetic metadata.

    Raises KeyError naming the key when a prediction's (image, object) is not in ``scenes``."""
    metas = object_metadata(scenes)
    missing = [k for k in predictions if k not in metas]
    if missing:
        raise UnknownKey(f"predictions for (image, object) keys not in the scenes: {missing[:5]}")
    checked = [check_target(sentence, metas[key]) for key, sentence in predictions.items()
               if metas[key] is not None]
    if not checked:
        return {"target_category_accuracy": None, "target_colour_accuracy": None, "target_both_accuracy": None,
                "target_checked": 0, "target_check_status": "n/a: no synthetic metadata in these scenes"}
    n = len(checked)
    return {"target_category_accuracy": 100.0 * sum(c["category_ok"] is True for c in checked) / n,
            "target_colour_accuracy": 100.0 * sum(c["colour_ok"] for c in checked) / n,
            "target_both_accuracy": 100.0 * sum(c["both_ok"] for c in checked) / n,
            "target_checked": n,
            "target_check_status": f"ok: {n} of {len(predictions)} sentences checked against synthetic metadata"}
