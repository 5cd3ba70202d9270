"""Unique identification: does a sentence pick its target out of the scene, look-alikes included?

The paper's central claim is that CRT names the target *unambiguously*, with a spatial referring expression
where look-alikes exist (docs/design.md §6). On synthetic data every object's category, colours, pattern, size,
shine and bin are known (``SceneObject.extra["synthetic"]``), so a sentence can be *executed* against the scene:

1. **Description.** The target phrase of :func:`crt_core.evaluation.target_check.find_target_noun` gives the
   category (or none: "the red thing") and the colours; pattern, size and shine words in that phrase narrow it
   further. The candidates are the scene's objects that fit every word said.
2. **Source bin.** A location phrase that is not the destination (:mod:`.destination`: role ``source``, or the
   first of two location phrases) keeps the candidates in that bin.
3. **Position.** A direction word in the target phrase, outside bin names ("the leftmost red can", "the red can
   on the left", "the upper one") keeps the candidate farthest that way (box centres), when it is farthest by a
   margin; otherwise the expression picks out nobody.
4. **Neighbour.** "next to / near / beside / close to / by the <description>" keeps the candidates whose nearest
   object fitting that description is closer to them than to any other candidate.

The sentence identifies its target when exactly the target remains. A sentence with no target phrase, or whose
words fit no object, identifies nothing. The rule is checked against the generator's own record of which
references are unique (``tests/test_identification.py``); it reads English, so it is an estimate, and the
references' share is reported beside every model's. :func:`spatial_expression_verdicts` runs rules 2-4 the other
way round, per kind, and :func:`false_spatial_expressions` lists its reasons for the error analysis's SE: which
spatial expression is false for the target.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from crt_core.data.records import BBox, Scene, ref_key
from crt_core.data.synth_lexicon import PATTERN_WORDS, SHINE_WORDS, SIZE_WORDS
from crt_core.errors import UnknownKey
from crt_core.evaluation.destination import find_locations, parse_destination
from crt_core.evaluation.target_check import (COLOUR_SYNONYMS, colours_before, find_target_noun, synthetic_meta,
                                              tokens_of)

DIRECTION_WORDS: dict[str, str] = {
    "left": "left", "leftmost": "left", "right": "right", "rightmost": "right", "top": "top", "topmost": "top",
    "upper": "top", "uppermost": "top", "highest": "top", "bottom": "bottom", "bottommost": "bottom",
    "lower": "bottom", "lowermost": "bottom", "lowest": "bottom"}
RELATION_WORDS = ("next to", "close to", "adjacent to", "right by", "near", "beside", "alongside", "by", "nearby",
                  "to the left of", "to the right of", "to left of", "to right of", "left of", "right of",
                  "above", "below", "under", "underneath", "beneath")
VERTICAL_WORDS = {"top", "upper", "bottom", "lower"}
HORIZONTAL_WORDS = {"left", "right"}
PATTERN_OF = {w: p for p, words in PATTERN_WORDS.items() for phrase in words for w in phrase.split()}
SIZE_OF = {w: s for s, words in SIZE_WORDS.items() for w in words}
POSITION_MARGIN = 0.25     # the chosen candidate beats the runner-up by this fraction of its box's smaller side


def _centre(box: BBox) -> tuple[float, float]:
    return box.x + box.width / 2, box.y + box.height / 2


def _fits(meta: Mapping[str, Any], category: str | None, colours: Sequence[str], words: Sequence[str]) -> bool:
    """Does an object's metadata fit the description (category if named, every colour, pattern/size/shine)?"""
    if category is not None and meta.get("category") != category:
        return False
    own = {COLOUR_SYNONYMS.get(c, c) for c in meta.get("colours", ())}
    if any(c not in own for c in colours):
        return False
    for w in words:
        if w in PATTERN_OF and meta.get("pattern") != PATTERN_OF[w]:
            return False
        if w in SIZE_OF and meta.get("size") != SIZE_OF[w]:
            return False
        if w in SHINE_WORDS and not meta.get("shiny"):
            return False
    return True


def _describe(tokens: list[str], start: int) -> tuple[str | None, list[str], int, int] | None:
    """(category, colours, phrase start, phrase end) of the first noun phrase at or after ``start``."""
    found = find_target_noun(tokens[start:])
    if found is None:
        return None
    s, e, category = found
    colours, first = colours_before(tokens[start:], s)
    return category, colours, start + first, start + e


def object_descriptions(sentence: str) -> list[tuple[str | None, list[str], int, int]]:
    """Every object description of ``sentence`` in order, the target's first: (category, canonical colours in
    sentence order, phrase start, phrase end) over :func:`~crt_core.evaluation.target_check.tokens_of`'s tokens,
    each noun phrase found after the end of the one before (rule 1's reading, applied again to the rest: the
    neighbour of "the white cup next to the white jar" is a description of its own)."""
    tokens = tokens_of(sentence)
    found, start = [], 0
    while (described := _describe(tokens, start)) is not None:
        found.append(described)
        start = described[3]
    return found


def _source_bin(sentence: str) -> str | None:
    locations = find_locations(sentence)
    sources = [loc for loc in locations if loc.role == "source"]
    if sources:
        return sources[0].code
    first = locations[0] if len(locations) >= 2 else None     # of two location phrases, the first one,
    if first is not None and (first.code != parse_destination(sentence)        # unless it is the destination
                              or first.role not in ("destination", "weak")):
        return first.code
    return None


def _is_bin_word(tokens: list[str], k: int) -> bool:
    """A direction word that is part of a bin's name: "top-right", or next to a word of the other axis."""
    w = tokens[k]
    if "-" in w:
        return True
    other = HORIZONTAL_WORDS if w in VERTICAL_WORDS or DIRECTION_WORDS.get(w) in ("top", "bottom") \
        else VERTICAL_WORDS
    return any(0 <= j < len(tokens) and tokens[j] in other for j in (k - 1, k + 1))


def _count_form_direction(tokens: list[str]) -> str | None:
    """"there are two red cups in ..., move the one on the left": the direction after "one on/at the"."""
    for k in range(len(tokens) - 3):
        if tokens[k] == "one" and tokens[k + 1] in ("on", "at") and tokens[k + 2] == "the" \
                and tokens[k + 3] in DIRECTION_WORDS:
            return DIRECTION_WORDS[tokens[k + 3]]
    return None


def _farthest(cands: list[int], boxes: Sequence[BBox], direction: str) -> list[int]:
    """The candidate farthest in ``direction`` when it wins by the margin, else none."""
    sign, axis = {"left": (-1, 0), "right": (1, 0), "top": (-1, 1), "bottom": (1, 1)}[direction]
    ranked = sorted(cands, key=lambda j: -sign * _centre(boxes[j])[axis])
    if len(ranked) < 2:
        return ranked
    best, second = ranked[0], ranked[1]
    gap = abs(_centre(boxes[best])[axis] - _centre(boxes[second])[axis])
    return [best] if gap >= POSITION_MARGIN * min(boxes[best].width, boxes[best].height) else []


def _target_directions(tokens: list[str], p0: int, p1: int) -> list[str]:
    """Rule 3's direction words: in the target phrase and "on the left" after it (outside bin names), or the
    count form's "the one on the left"."""
    counted = _count_form_direction(tokens)
    if counted:
        return [counted]
    window = range(p0, min(len(tokens), p1 + 4))
    return [DIRECTION_WORDS[tokens[k]] for k in window if tokens[k] in DIRECTION_WORDS and not _is_bin_word(tokens, k)]


def _relation_anchors(tokens: list[str], p1: int, metas: Sequence[Mapping[str, Any]]
                      ) -> tuple[str, list[int]] | None:
    """Rule 4's relation after the target phrase: (relation words, indices of the objects fitting the
    neighbour's description), or None when no relation word is followed by a description."""
    text = " ".join(tokens[p1:])
    for rel in RELATION_WORDS:
        k = text.find(rel + " ")
        if k < 0:
            continue
        rest = text[k + len(rel) + 1:].split()
        other = _describe(rest, 0)
        if other is None:
            return None
        n_cat, n_col, q0, q1 = other
        return rel, [j for j, m in enumerate(metas) if _fits(m, n_cat, n_col, rest[q0:q1])]
    return None


def _nearest_to_anchor(cands: list[int], anchors: list[int], boxes: Sequence[BBox]) -> list[int]:
    """The candidates whose nearest anchor (another object) is closer to them than to any other candidate."""
    def dist(a: int, b: int) -> float:
        (ax, ay), (bx, by) = _centre(boxes[a]), _centre(boxes[b])
        return math.hypot(ax - bx, ay - by)

    keep = []
    for c in cands:
        near = [a for a in anchors if a != c]
        if near and all(min(dist(c, a) for a in near) < min(dist(o, a) for a in near) for o in cands if o != c):
            keep.append(c)
    return keep


def resolve_referent(sentence: str, metas: Sequence[Mapping[str, Any]], boxes: Sequence[BBox]) -> list[int]:
    """The indices of the scene's objects that ``sentence`` can refer to, after every constraint it states."""
    tokens = tokens_of(sentence)
    described = _describe(tokens, 0)
    if described is None:
        return []
    category, colours, p0, p1 = described
    if category is None and not colours:
        return []                                     # "the thing": no description at all
    phrase = tokens[p0:p1]
    cands = [j for j, m in enumerate(metas) if _fits(m, category, colours, phrase)]
    source = _source_bin(sentence)
    if source is not None:
        in_bin = [j for j in cands if metas[j].get("bin") == source]
        cands = in_bin if in_bin else cands
    directions = _target_directions(tokens, p0, p1)
    if directions and len(cands) > 1:
        cands = _farthest(cands, boxes, directions[0])
    if len(cands) >= 2:
        relation = _relation_anchors(tokens, p1, metas)
        if relation is not None:
            cands = _nearest_to_anchor(cands, relation[1], boxes)
    return cands


def spatial_expression_verdicts(sentence: str, metas: Sequence[Mapping[str, Any]], boxes: Sequence[BBox],
                                target: int) -> dict[str, str | None]:
    """Each kind of spatial referring expression ``sentence`` uses for object ``target`` (the kinds of
    :func:`spatial_expression_kinds`, in rule order) → None when it holds for the target, else a short reason why
    it is false (the paper's SE); empty when the sentence names no target or uses none. Judged as if the sentence
    meant the target, whatever its colour and category words say (those are STE/MTE), so the candidates are the
    target, its look-alikes (its category and colours, and the phrase's size, pattern and shine words) and the
    objects the description fits:

    - **source bin** (rule 2): false when the bin the sentence takes the object from is not the target's;
    - **position** (rule 3): false when the direction does not pick the target out of the candidates (another is
      farther that way, or none by the margin);
    - **neighbour** (rule 4): false when no other object fits the neighbour's description ("next to the blue
      sandal" where there is none), or another candidate is closer to it than the target.
    """
    tokens = tokens_of(sentence)
    described = _describe(tokens, 0)
    if described is None:
        return {}
    category, colours, p0, p1 = described
    own, phrase = metas[target], tokens[p0:p1]
    cands = sorted({target, *(j for j, m in enumerate(metas) if _fits(m, category, colours, phrase)
                              or _fits(m, own.get("category"), own.get("colours", ()), phrase))})
    verdicts: dict[str, str | None] = {}
    source = _source_bin(sentence)
    if source is not None:
        verdicts["source bin"] = None if metas[target].get("bin") in (None, source) else \
            f"source bin {source}, but the target is in {metas[target].get('bin')}"
    directions = _target_directions(tokens, p0, p1)
    if directions:
        verdicts["position"] = None if len(cands) <= 1 or _farthest(cands, boxes, directions[0]) == [target] else \
            f"'{directions[0]}' does not pick the target out of {len(cands)} candidates"
    relation = _relation_anchors(tokens, p1, metas)
    if relation is not None:
        rel, anchors = relation
        verdicts["neighbour"] = None
        if not [a for a in anchors if a != target]:
            verdicts["neighbour"] = f"'{rel}' names a neighbour that is not in the scene"
        elif len(cands) > 1 and _nearest_to_anchor(cands, anchors, boxes) != [target]:
            verdicts["neighbour"] = f"'{rel}': the target is not the candidate nearest that neighbour"
    return verdicts


def false_spatial_expressions(sentence: str, metas: Sequence[Mapping[str, Any]], boxes: Sequence[BBox],
                              target: int) -> list[str]:
    """The spatial referring expressions of ``sentence`` that are false for object ``target`` of the scene (the
    paper's SE), each as a short reason in rule order (source bin, position, neighbour); empty when it states none
    or all hold. The reasons of :func:`spatial_expression_verdicts`, which gives the verdict per kind."""
    return [reason for reason in spatial_expression_verdicts(sentence, metas, boxes, target).values() if reason]


def spatial_expression_kinds(sentence: str, metas: Sequence[Mapping[str, Any]]) -> list[str]:
    """The kinds of spatial referring expression ``sentence`` uses for its target, in rule order: "source bin"
    (rule 2), "position" (rule 3: a direction word outside bin names) and "neighbour" (rule 4: a relation word
    followed by a description). Empty when it names no target or uses none."""
    tokens = tokens_of(sentence)
    described = _describe(tokens, 0)
    if described is None:
        return []
    _, _, p0, p1 = described
    kinds = []
    if _source_bin(sentence) is not None:
        kinds.append("source bin")
    if _target_directions(tokens, p0, p1):
        kinds.append("position")
    if _relation_anchors(tokens, p1, metas) is not None:
        kinds.append("neighbour")
    return kinds


def plan_label(sentence: str) -> int:
    """1 when the sentence singles its target out in space (any kind of spatial referring expression), else 0:
    the text label of the spatial plan (:mod:`crt_core.models.spatial_plan`), read from the words alone, never
    from a scene."""
    return int(bool(spatial_expression_kinds(sentence, ())))


OPPOSITE_DIRECTION = {"left": "right", "right": "left", "leftmost": "rightmost", "rightmost": "leftmost",
                      "top": "bottom", "bottom": "top", "upper": "lower", "lower": "upper", "topmost": "bottommost",
                      "bottommost": "topmost", "uppermost": "lowermost", "lowermost": "uppermost",
                      "highest": "lowest", "lowest": "highest"}


def flip_target_direction(sentence: str) -> str | None:
    """The sentence with every direction word of its *target* phrase (rule 3's words, outside bin names) turned
    to the opposite ("the left red can" → "the right red can"; the bins are left as they are), as lower-case
    tokens joined by spaces; None when the target phrase has no direction word."""
    tokens = tokens_of(sentence)
    described = _describe(tokens, 0)
    if described is None:
        return None
    _, _, p0, p1 = described
    window = range(p0, min(len(tokens), p1 + 4))
    hits = [k for k in window if tokens[k] in OPPOSITE_DIRECTION and not _is_bin_word(tokens, k)]
    if not hits:
        return None
    return " ".join(OPPOSITE_DIRECTION[w] if k in hits else w for k, w in enumerate(tokens))


def describes_target(sentence: str, metas: Sequence[Mapping[str, Any]], target: int) -> bool:
    """Whether the sentence's target description (category if named, colours, pattern/size/shine words) fits the
    target object itself; False when it names nothing ("the thing")."""
    described = _describe(tokens_of(sentence), 0)
    if described is None:
        return False
    category, colours, p0, p1 = described
    if category is None and not colours:
        return False
    return _fits(metas[target], category, colours, tokens_of(sentence)[p0:p1])


def identifies_target(sentence: str, scene: Scene, object_index: int) -> bool | None:
    """True when ``sentence`` leaves exactly the target; None on data without synthetic metadata."""
    metas = [synthetic_meta(o.extra) for o in scene.objects]
    if any(m is None for m in metas):
        return None
    return resolve_referent(sentence, metas, [o.bbox for o in scene.objects]) == [object_index]


def identification_hits(predictions: Mapping[str, str], scenes: Sequence[Scene]) -> dict[str, float]:
    """Per look-alike target key, 100 when its sentence singles the target out, else 0 (what
    :func:`identification_scores` averages; the claims table bootstraps it over images). Keys outside the scenes
    raise :class:`UnknownKey`; targets without synthetic metadata are left out."""
    by_key = {ref_key(s.image_file, i): (s, i) for s in scenes for i in range(len(s.objects))}
    missing = [k for k in predictions if k not in by_key]
    if missing:
        raise UnknownKey(f"predictions for (image, object) keys not in the scenes: {missing[:5]}")
    hits = {}
    for key, sentence in predictions.items():
        scene, i = by_key[key]
        meta = synthetic_meta(scene.objects[i].extra)
        if meta is not None and meta.get("ambiguous"):
            hit = identifies_target(sentence, scene, i)
            if hit is not None:
                hits[key] = 100.0 * hit
    return hits


def identification_scores(predictions: Mapping[str, str], scenes: Sequence[Scene]) -> dict[str, Any]:
    """Unique identification of look-alike targets (×100): the share of predictions that pick their target
    out, and the references' share on the same objects; None without synthetic metadata."""
    by_key = {ref_key(s.image_file, i): (s, i) for s in scenes for i in range(len(s.objects))}
    missing = [k for k in predictions if k not in by_key]
    if missing:
        raise UnknownKey(f"predictions for (image, object) keys not in the scenes: {missing[:5]}")
    outputs, refs = [], []
    for key, sentence in predictions.items():
        scene, i = by_key[key]
        meta = synthetic_meta(scene.objects[i].extra)
        if meta is None or not meta.get("ambiguous"):
            continue
        outputs.append(identifies_target(sentence, scene, i))
        refs.extend(identifies_target(r, scene, i) for r in scene.objects[i].instructions)
    if not outputs or None in outputs:
        return {"unique_id_share": None, "unique_id_reference_share": None, "unique_id_targets": 0,
                "unique_id_status": "n/a: no look-alike targets with synthetic metadata"}
    return {"unique_id_share": 100.0 * sum(outputs) / len(outputs),
            "unique_id_reference_share": 100.0 * sum(bool(r) for r in refs) / len(refs),
            "unique_id_targets": len(outputs),
            "unique_id_status": f"ok: {len(outputs)} look-alike targets checked against the scene"}
