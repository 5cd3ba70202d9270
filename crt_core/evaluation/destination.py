"""A rule-based parser for the destination bin of a fetching instruction (docs/design.md §6).

``parse_destination("move the red can in the top left box to the lower right bin") == "br"``: it finds the
DESTINATION phrase, not the source location. Its accuracy on reference sentences is reported as its own check,
and on generated sentences it measures whether a model says the right bin.

Rules, in order:

1. **Tokens.** Lower case; hyphens, apostrophes and punctuation become spaces (``top-right`` → ``top right``,
   ``that's`` → ``that s``); an immediately repeated word is dropped (``at at``). One-letter slips (a swap, a dropped, doubled or replaced letter; the real and the
   synthetic data both have them) are repaired conservatively: a location word only when its neighbour is an
   exact location word of the other axis (``bottom letf`` → ``bottom left``), ``the`` (``te``, ``teh``) and the
   placing verbs (``puut``) anywhere; never words that are real look-alikes (``light``, ``lift``, ``pot``).
2. **Location phrases.** A vertical word (top/upper/up, bottom/lower/down) *adjacent* to a horizontal word
   (left/right), in either order: ``top left``, ``right top``, ``upper-left``, ``lower right hand corner``.
   ``up``/``down`` count only when not a verb particle (``pick up right ...``, ``put down left ...``). A lone
   ``left``/``right``/``top`` (``the one on the left``) is a relation between objects, not a bin.
3. **Its marker.** Walking back from the phrase over determiners gives the preposition that introduces it. If that
   preposition hangs off a bin noun or a region noun (``in the box at the top right``,
   ``to the one in the upper left``, ``at the top of the top left box``), the outer preposition is the marker.
4. **Role of the marker.**
   - ``to``/``into``/``onto``/``toward(s)`` → destination (but ``next to``/``close to``/``near to`` → neither).
   - ``from``, ``out of``, ``off`` → source.
   - ``in``/``on``/``at``/``inside``/``within``: after a pronoun (``put it in``, ``drop them at``), or right after
     a placing verb (``put in``, ``place on``), particles ``down/back/away/over`` skipped → destination; after a
     relative clause (``that is in``, ``which sits on``, ``located at``) → source; otherwise *weak*.
   - Anything else (no preposition, ``of``, ``by``) → neither.
5. **Decision.** The last destination phrase wins. Without one, weak phrases decide: if there are two or more,
   the last is the destination (``put the can in the top left box in the bottom right one``); a single weak
   phrase is the destination only when a placing verb (put/place/drop/set/...) or a wanting verb
   (``i want the can in ...``) comes before it
   (``put the green sachet in the upper left box``) and no ``away`` follows it (``put the pen in the top left
   box away``); after a motion verb (move/take/bring/grab/pick up) it qualifies the object, so it is the source
   (``move the can in the top left box``). Otherwise ``None``.

Codes are the dataset's ``tl``/``tr``/``bl``/``br`` (:data:`crt_core.data.records.DEST_CODES`).
"""
from __future__ import annotations

import functools
import re
from collections.abc import Mapping
from dataclasses import dataclass

from crt_core.data.records import DEST_CODES

VERTICAL = {"top": "t", "upper": "t", "up": "t", "bottom": "b", "lower": "b", "down": "b"}
HORIZONTAL = {"left": "l", "right": "r"}
# "pick up", "put down": particles, not locations, when they follow these verbs.
PARTICLE_VERBS = {"pick", "picks", "picking", "picked", "lift", "lifts", "lifting", "lifted", "take", "takes",
                  "taking", "took", "grab", "grabs", "grabbing", "grabbed", "scoop", "put", "puts", "putting",
                  "set", "sets", "setting", "lay", "lays", "laying", "place", "places", "placing", "placed",
                  "drop", "drops", "dropping", "dropped", "bring", "brings", "bringing", "brought", "move",
                  "moves", "moving", "moved"}

DETERMINERS = {"the", "a", "an", "this", "that", "those", "these", "its", "their", "other", "empty", "same"}
DEST_PREPS = {"to", "into", "onto", "toward", "towards"}
SOURCE_PREPS = {"from", "off"}
WEAK_PREPS = {"in", "on", "at", "inside", "within"}
LINK_PREPS = WEAK_PREPS | {"of"}         # may hang off a bin/region noun inside an outer phrase
ALL_PREPS = DEST_PREPS | SOURCE_PREPS | WEAK_PREPS | {"of"}
NEAR_WORDS = {"next", "close", "closer", "closest", "near", "nearer", "nearest", "adjacent", "similar"}
PRONOUNS = {"it", "them", "this", "these", "those"}
PARTICLES = {"down", "back", "away", "over"}
RELATIVE_WORDS = {"that", "which", "who", "is", "are", "s", "was", "sits", "sitting", "sit", "located", "lying",
                  "lies", "standing", "stands", "resting", "rests", "found", "kept", "stored", "currently", "now",
                  "placed", "being"}
PLACING_VERBS = {"put", "puts", "putting", "place", "places", "placing", "drop", "drops", "dropping", "set",
                 "sets", "setting", "insert", "inserts", "stick", "throw", "throws", "toss", "tosses", "leave",
                 "leaves", "store", "stores", "deposit", "deposits", "stash", "lay", "lays", "stuff", "shove",
                 "dump", "dumps", "pack", "keep", "rest", "release", "position"}
# "it belongs in ...", "should be in ...", "goes in ...": a weak preposition right after these introduces the goal.
GOAL_VERBS = {"belongs", "belong", "goes", "go", "be", "ends", "end"}
# "i want the can in the top left box": a single weak phrase after these is the destination, like a placing verb.
WANTING_VERBS = {"want", "wants", "need", "needs", "like"}
BIN_NOUNS = {"bin", "bins", "box", "boxes", "container", "containers", "corner", "corners", "basket", "baskets",
             "one", "area", "section", "tray", "compartment", "quadrant", "part", "side", "region", "crate",
             "bucket", "space", "spot", "zone", "square", "cell", "slot"}
REGION_NOUNS = {"top", "bottom", "side", "edge", "corner", "middle", "centre", "center", "front", "back", "end",
                "part", "half"}

ROLES = ("destination", "source", "weak", "neither")
_TOKEN = re.compile(r"[a-z0-9]+")

# Typo repair (rule 1). Real words one edit away from a target are never "repaired".
LOCATION_TARGETS = ("top", "upper", "bottom", "lower", "left", "right")
PLACING_TARGETS = ("put", "place", "drop", "insert", "deposit")
LOOKALIKES = {"light", "lights", "eight", "night", "tight", "fight", "sight", "might", "bright", "lift", "lifts",
              "loft", "lent", "lefty", "power", "tower", "lover", "loser", "lowe", "tip", "tap", "toy", "toe",
              "stop", "tops", "supper", "upped", "pot", "pots", "but", "out", "pat", "pit", "pub", "putt", "pup",
              "plate", "plane", "places", "drip", "prop", "crop", "she", "then", "they", "thee", "tie", "tea",
              "tee", "thy", "he", "ten", "tin", "tub", "tube", "tubes", "tape", "type", "two", "toe", "ton", "tho",
              "bottoms", "form", "frog", "prom", "onto", "into", "unto", "upon", "lefts", "rights", "nut", "cut",
              "hut", "gut", "rut", "jut", "palace", "space", "droop", "tow", "tot", "tom", "too", "slower",
              "mower", "lest", "wright", "bight", "uppers"}


def _one_edit(a: str, b: str) -> bool:
    """True when ``a`` and ``b`` differ by exactly one insertion, deletion, substitution or adjacent swap."""
    if a == b or abs(len(a) - len(b)) > 1:
        return False
    if len(a) == len(b):
        diff = [k for k in range(len(a)) if a[k] != b[k]]
        return len(diff) == 1 or (len(diff) == 2 and diff[1] == diff[0] + 1
                                  and a[diff[0]] == b[diff[1]] and a[diff[1]] == b[diff[0]])
    short, long_ = (a, b) if len(a) < len(b) else (b, a)
    return any(long_[:k] + long_[k + 1:] == short for k in range(len(long_)))


@functools.lru_cache(maxsize=1)
def _known_words() -> frozenset[str]:
    return frozenset(set(VERTICAL) | set(HORIZONTAL) | PARTICLE_VERBS | DETERMINERS | ALL_PREPS | NEAR_WORDS | PRONOUNS
            | PARTICLES | RELATIVE_WORDS | PLACING_VERBS | BIN_NOUNS | REGION_NOUNS | LOOKALIKES
            | {"up", "and", "it", "of", "away", "out", "is"})


@functools.lru_cache(maxsize=65536)      # a word's repair depends on the word alone: each distinct word once
def _repair(word: str, targets: tuple[str, ...], known: frozenset[str]) -> str | None:
    if len(word) < 2 or word in known:
        return None
    hits = [t for t in targets if _one_edit(word, t)]
    return hits[0] if len(hits) == 1 else None


def repair_typos(tokens: list[str]) -> list[str]:
    """Rule 1's conservative one-edit repairs (see the module docstring); exact tokens are never changed."""
    known = _known_words()
    out = list(tokens)
    for i, word in enumerate(tokens):
        fixed = _repair(word, ("the",), known) or _repair(word, PLACING_TARGETS, known)
        if fixed is not None:
            out[i] = fixed
            continue
        fixed = _repair(word, LOCATION_TARGETS, known) if len(word) >= 3 else None
        if fixed is None:
            continue
        other = HORIZONTAL if fixed in VERTICAL else VERTICAL
        neighbours = [tokens[j] for j in (i - 1, i + 1) if 0 <= j < len(tokens)]
        if any(n in other and n not in ("up", "down") for n in neighbours):
            out[i] = fixed
    return out


@dataclass(frozen=True)
class Location:
    """A location phrase found in a sentence: its bin code, where it is, its marker and its role (rule 4)."""

    code: str          # "tl" | "tr" | "bl" | "br"
    start: int         # token index of the phrase's first word
    marker: str | None
    role: str          # one of ROLES


def tokens_of(sentence: str) -> list[str]:
    """Rule 1: lower-case word tokens; hyphens, apostrophes and punctuation separate words; typos repaired."""
    if not isinstance(sentence, str):
        raise TypeError(f"expected a sentence string, got {type(sentence).__name__}")
    words = _TOKEN.findall(sentence.lower())
    words = [w for k, w in enumerate(words) if k == 0 or w != words[k - 1]]     # "at at", "the the"
    return repair_typos(words)


def _is_vertical(tokens: list[str], i: int) -> bool:
    word = tokens[i]
    if word not in VERTICAL:
        return False
    if word in ("up", "down") and i > 0 and tokens[i - 1] in PARTICLE_VERBS | PRONOUNS:
        return False      # "pick up", "put it down"
    return True


def _location_spans(tokens: list[str]) -> list[tuple[int, str]]:
    """Rule 2: (start index, code) of every adjacent vertical+horizontal pair, either order."""
    spans = []
    i = 0
    while i < len(tokens) - 1:
        a, b = tokens[i], tokens[i + 1]
        if _is_vertical(tokens, i) and b in HORIZONTAL:
            spans.append((i, VERTICAL[a] + HORIZONTAL[b]))
            i += 2
        elif a in HORIZONTAL and b in VERTICAL and not (b in ("up", "down") and _next_is_preposition(tokens, i + 1)):
            spans.append((i, VERTICAL[b] + HORIZONTAL[a]))
            i += 2
        else:
            i += 1
    return spans


def _next_is_preposition(tokens: list[str], i: int) -> bool:
    """"... the right up to the box": ``up`` followed by a preposition is a particle, not a location."""
    return i + 1 < len(tokens) and tokens[i + 1] in ALL_PREPS


def _skip_back(tokens: list[str], i: int, words: set[str]) -> int:
    while i >= 0 and tokens[i] in words:
        i -= 1
    return i


def _marker_index(tokens: list[str], start: int) -> int | None:
    """Rule 3: index of the preposition that introduces the phrase starting at ``start`` (outermost), or None."""
    i = _skip_back(tokens, start - 1, DETERMINERS | VERTICAL.keys() | HORIZONTAL.keys())
    if i < 0 or tokens[i] not in ALL_PREPS:
        return None
    while tokens[i] in LINK_PREPS:
        # [outer prep] [det] (bin noun | region noun) [relative words] <tokens[i]> ...
        k = _skip_back(tokens, i - 1, RELATIVE_WORDS)
        if k < 0 or tokens[k] not in BIN_NOUNS | REGION_NOUNS:
            break
        k = _skip_back(tokens, k - 1, DETERMINERS | VERTICAL.keys() | HORIZONTAL.keys())
        if k < 0 or tokens[k] not in ALL_PREPS:
            break
        i = k
    return i


def _role(tokens: list[str], m: int | None) -> str:
    """Rule 4: the role a phrase gets from its marker at index ``m``."""
    if m is None:
        return "neither"
    word = tokens[m]
    before = tokens[m - 1] if m > 0 else ""
    if word in DEST_PREPS:
        return "neither" if before in NEAR_WORDS else "destination"
    if word in SOURCE_PREPS:
        return "source"
    if word == "of":
        return "source" if before == "out" else "neither"
    # weak prepositions: in / on / at / inside / within
    p = _skip_back(tokens, m - 1, PARTICLES)
    prev = tokens[p] if p >= 0 else ""
    if prev in PRONOUNS or prev in PLACING_VERBS or prev in GOAL_VERBS:
        return "destination"
    if before in RELATIVE_WORDS:
        return "source"
    return "weak"


def find_locations(sentence: str) -> list[Location]:
    """Every location phrase of ``sentence`` with its marker and role (rules 1-4), in reading order."""
    tokens = tokens_of(sentence)
    out = []
    for start, code in _location_spans(tokens):
        m = _marker_index(tokens, start)
        out.append(Location(code=code, start=start, marker=None if m is None else tokens[m],
                            role=_role(tokens, m)))
    return out


def parse_destination(sentence: str) -> str | None:
    """The destination bin ``"tl" | "tr" | "bl" | "br"`` a fetching instruction names, or None (rule 5)."""
    tokens = tokens_of(sentence)
    locations = find_locations(sentence)
    dest = [loc for loc in locations if loc.role == "destination"]
    if dest:
        return dest[-1].code
    weak = [loc for loc in locations if loc.role == "weak"]
    if len(weak) >= 2:
        return weak[-1].code
    if len(weak) == 1:
        placing_before = any(t in PLACING_VERBS or t in WANTING_VERBS for t in tokens[: weak[0].start])
        away_after = "away" in tokens[weak[0].start:]
        return weak[0].code if placing_before and not away_after else None
    return None


def destination_accuracy(sentences: Mapping[str, str], gold: Mapping[str, str]) -> dict:
    """Parser accuracy against gold bins.

    Returns ``n``; ``accuracy`` (share parsed to the gold bin, None counting as wrong); ``coverage`` (share parsed
    to any bin); ``accuracy_when_parsed`` (None when nothing parsed); ``confusion[gold][predicted or "none"]`` counts; ``errors``, up to 20
    ``(id, sentence, gold, predicted)`` for inspection.
    """
    missing = [k for k in gold if k not in sentences]
    extra = [k for k in sentences if k not in gold]
    if missing or extra:
        raise ValueError(f"sentences and gold have different ids: {len(missing)} gold id(s) without a sentence "
                         f"(e.g. {missing[:3]}), {len(extra)} sentence id(s) without gold (e.g. {extra[:3]})")
    if not gold:
        raise ValueError("destination_accuracy: no sentences")
    confusion = {g: {p: 0 for p in (*DEST_CODES, "none")} for g in DEST_CODES}
    correct = parsed = 0
    errors = []
    for key, code in gold.items():
        if code not in DEST_CODES:
            raise ValueError(f"gold[{key!r}]: dest_box {code!r} is not one of {DEST_CODES}")
        sentence = sentences[key]
        if not isinstance(sentence, str):
            raise ValueError(f"sentences[{key!r}]: expected a string, got {type(sentence).__name__}")
        pred = parse_destination(sentence)
        confusion[code][pred or "none"] += 1
        parsed += pred is not None
        correct += pred == code
        if pred != code and len(errors) < 20:
            errors.append((key, sentence, code, pred))
    n = len(gold)
    return {"n": n, "accuracy": correct / n, "coverage": parsed / n,
            "accuracy_when_parsed": correct / parsed if parsed else None,
            "confusion": confusion, "errors": errors}
