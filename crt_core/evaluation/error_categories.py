"""The paper's error categories, decided automatically for one generated sentence (section V-D; docs/design.md §1).

Kambara & Sugiura (2021) put each erroneous output in one category by its main cause. Here every category has a
rule, judged against the scene (synthetic metadata where a rule needs it):

- **STE**, serious target object error, and **MTE**, minor target object error: errors in the target's colour
  or shape, from :func:`crt_core.evaluation.target_check.check_target` and the generator's metadata. One error
  is *minor*, as in the paper's "blue and white striped sandals" → "blue and white tube" (right colours, a wrong
  category of the same shape):

  - a wrong category whose shape words (:data:`crt_core.data.synth_objects.CATEGORIES`: round, long, flat ...)
    share one with the target's (sandal and tube are both long);
  - a shape word the target's category does not have ("the round red thing" for a long marker);
  - some colours wrong while another colour said is right ("blue and yellow box" for a blue and white box).

  An error is *serious* when the description fits another object, as in "white gloves" → "white and green
  box": a wrong category of another shape, colours none of which is right ("orange and black ball" for a pink
  one), two minor errors together, or no target described at all (no noun phrase and no colour or shape word
  anywhere, or a bare "the thing"). Any serious error makes STE, else one minor error makes MTE. "White" for a
  shiny silver object is no error (its highlight looks white: the paper's failure case, which the generator's
  annotators write too).
- **DE**, destination error: :func:`crt_core.evaluation.destination.parse_destination` is not the requested bin
  (no bin named counts as an error).
- **SE**, spatial referring expression error: a spatial expression that is false in the scene, from
  :func:`crt_core.evaluation.identification.false_spatial_expressions` (a source bin the target is not in, a
  direction that does not pick it out of its look-alikes, a neighbour that is not there or not the nearest).
- **O**, others: an empty output; a repetition ("white and white bottle", "the the", a phrase said twice in a
  row); broken grammar (ending on an article, a preposition or "and"; an article before another article or a
  preposition: "the to box").

**One main cause per output**, in :data:`PRIORITY` order: empty → O; then STE, DE, SE, MTE, O. The order is how
surely the error makes the instruction fail: with an STE the robot is told about another object, with a DE it
puts the right object in the wrong bin; a false spatial expression (SE) misleads only where it is needed, among
look-alikes; with an MTE a listener still finds the target; an O (a repetition, a grammar slip) keeps the
meaning. Every rule that fired is kept in the verdict's ``found`` and ``reasons``, so a person reviewing the
sheet sees secondary errors too. Without synthetic metadata (real PFN-PIC) STE, MTE and SE cannot be judged
and are left to a person; DE and O are decided on any data.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from crt_core.data.records import Scene
from crt_core.data.synth_lexicon import SHAPE_WORDS
from crt_core.data.synth_objects import CATEGORIES as OBJECT_CATEGORIES
from crt_core.evaluation.destination import parse_destination
from crt_core.evaluation.identification import false_spatial_expressions
from crt_core.evaluation.target_check import COLOUR_SYNONYMS, check_target, synthetic_meta, tokens_of

CATEGORIES = ("STE", "MTE", "DE", "SE", "O")
PRIORITY = ("STE", "DE", "SE", "MTE", "O")          # after "empty → O"; see the module docstring
CORRECT = "correct"
SHAPE_OF_WORD: dict[str, set[str]] = {}
for _shape, _words in SHAPE_WORDS.items():
    for _w in [_shape, *_words]:
        SHAPE_OF_WORD.setdefault(_w, set()).add(_shape)
ARTICLES = {"the", "a", "an"}
PREPOSITIONS = {"to", "into", "onto", "from", "of", "in", "on", "at", "with", "off"}
BAD_ENDINGS = ARTICLES | PREPOSITIONS | {"and", "or"}


def form_faults(sentence: str) -> list[str]:
    """The O rules: why a sentence is empty, repetitive or broken (an empty list when none applies)."""
    tokens = tokens_of(sentence)
    if not tokens:
        return ["empty output"]
    faults = []
    for i in range(1, len(tokens) - 1):
        if tokens[i] == "and" and tokens[i - 1] == tokens[i + 1]:
            faults.append(f"repetition: '{tokens[i - 1]} and {tokens[i + 1]}'")
    for n in (1, 2, 3):
        for i in range(len(tokens) - 2 * n + 1):
            if tokens[i:i + n] == tokens[i + n:i + 2 * n]:
                faults.append(f"repetition: '{' '.join(tokens[i:i + n])}' twice in a row")
                break
    if tokens[-1] in BAD_ENDINGS:
        faults.append(f"broken grammar: ends on '{tokens[-1]}'")
    for a, b in zip(tokens, tokens[1:]):
        if a in ARTICLES and (b in ARTICLES or b in PREPOSITIONS) and a != b:
            faults.append(f"broken grammar: '{a} {b}'")
            break
    return faults


def _shapes(category: str | None) -> set[str]:
    return set(OBJECT_CATEGORIES[category].shape) if category in OBJECT_CATEGORIES else set()


def target_errors(sentence: str, meta: Mapping[str, Any]) -> tuple[str | None, list[str]]:
    """The STE/MTE rules against one object's synthetic ``meta``: ("serious" | "minor" | None, reasons)."""
    check = check_target(sentence, meta)
    if check["target_phrase"] is None:
        if any(w in COLOUR_SYNONYMS or w in SHAPE_OF_WORD for w in tokens_of(sentence)):
            return None, []                 # a description the parser cannot read ("the big blue long one")
        return "serious", ["no target described"]
    if check["category_named"] is None and not check["colours_named"] \
            and len(check["target_phrase"].split()) == 1:          # "the thing", "it ... the object"
        return "serious", ["no target described"]
    serious, minor = [], []
    true_cat, named = meta["category"], check["category_named"]
    shapes = _shapes(true_cat)
    if check["category_ok"] is False:
        shared = shapes & _shapes(named)
        (minor if shared else serious).append(
            f"category '{named}' for a {true_cat}" + (f" (both {sorted(shared)[0]})" if shared else
                                                      " (another shape)"))
    else:
        said = [w for w in check["target_phrase"].split() if w in SHAPE_OF_WORD]
        wrong_shape = [w for w in said if shapes and not (SHAPE_OF_WORD[w] & shapes)]
        if wrong_shape:
            minor.append(f"shape '{wrong_shape[0]}' for a {true_cat}")
    wrong = [c for c in check["wrong_colours"]          # shiny silver looks white (the paper's failure case)
             if not (c == "white" and meta.get("shiny") and "silver" in meta["colours"])]
    if wrong:
        right = [c for c in check["colours_named"] if c not in wrong]
        text = f"colour {' and '.join(wrong)} for a {' and '.join(meta['colours'])} object"
        (minor if right else serious).append(text + ("" if right else " (no colour right)"))
    if len(minor) >= 2:
        serious.append("two minor errors: " + " + ".join(minor))
        minor = []
    if serious:
        return "serious", serious + minor
    return ("minor", minor) if minor else (None, [])


def classify_output(sentence: str, scene: Scene, object_index: int, dest_box: str | None = None
                    ) -> dict[str, Any]:
    """One output's verdict: ``cause`` (its main category, or "correct"), ``labels`` (category → 0/1 for each
    category decidable here; exactly the cause is 1), ``found`` (every category whose rule fired, in
    :data:`PRIORITY` order) and ``reasons`` (one text per finding). ``dest_box`` defaults to the object's."""
    obj = scene.objects[object_index]
    dest_box = obj.dest_box if dest_box is None else dest_box
    meta = synthetic_meta(obj.extra)
    metas = [synthetic_meta(o.extra) for o in scene.objects]
    decidable = ["DE", "O"] + (["STE", "MTE"] if meta is not None else []) \
        + (["SE"] if all(m is not None for m in metas) else [])
    reasons: dict[str, list[str]] = {c: [] for c in CATEGORIES}
    faults = form_faults(sentence)
    if faults == ["empty output"]:
        return _verdict("O", {"O": faults}, decidable)
    reasons["O"] = faults
    said = parse_destination(sentence)
    if said != dest_box:
        reasons["DE"] = [f"names bin {said}, asked for {dest_box}" if said else f"names no bin, asked for {dest_box}"]
    if meta is not None:
        severity, why = target_errors(sentence, meta)
        if severity is not None:
            reasons["STE" if severity == "serious" else "MTE"] = why
    if "SE" in decidable:
        reasons["SE"] = false_spatial_expressions(sentence, metas, [o.bbox for o in scene.objects], object_index)
    found = [c for c in PRIORITY if reasons[c]]
    return _verdict(found[0] if found else CORRECT, reasons, decidable)


def _verdict(cause: str, reasons: Mapping[str, Sequence[str]], decidable: Sequence[str]) -> dict[str, Any]:
    found = [c for c in PRIORITY if reasons.get(c)]
    return {"cause": cause, "labels": {c: int(c == cause) for c in CATEGORIES if c in decidable},
            "found": found, "reasons": "; ".join(f"{c}: {r}" for c in found for r in reasons[c])}
