"""Output diagnostics of a run: does it say different things for different inputs, and how.

:func:`output_diagnostics` (written into every run's metrics.json by :func:`crt_core.experiments.grid.run_one`):

- ``distinct_sentences``: distinct generated sentences over the test queries (one per (image, object));
- ``distinct_per_object`` = distinct / objects, ``distinct_per_image`` = distinct / images (×100 both);
- ``mean_length``: mean number of tokens (whitespace split) of the generated sentences;
- ``spatial_share``: share (×100) of sentences whose *object phrase* holds a spatial expression
  (:func:`has_spatial_expression`);
- ``input_independent``: True when distinct sentences < 25% of test images (:data:`COLLAPSE_SHARE`): the model
  says (nearly) the same thing whatever it sees. :func:`collapse_warning` turns it into a visible message.

The object phrase (the rule): the sentence is lower-cased and split on spaces and punctuation; it ends at the
first *destination marker*: a placing verb (``put``, ``place``, ``drop``, ``set``, ``move it``), the pronoun
``it``/``them`` after ``and``/``then``, or a preposition of goal (``to``, ``into``, ``onto``, ``toward(s)``)
unless it is part of ``next to``/``close to``/``near to``. A spatial expression is one of :data:`SPATIAL_PHRASES`
(``next to``, ``left of``, ``right of``, ``beside``, ``near``, ``between``, ``in front of``, ``behind``,
``closest``, ``leftmost``, ``rightmost``, ``top``, ``bottom``) as whole words in that phrase. So in "pick up the
can next to the cup and put it in the top left box" the object phrase is "pick up the can next to the cup"
(spatial), in "pick up the blue can and put it in the upper right box" it is "pick up the blue can" (not).
"""
from __future__ import annotations

import re
from typing import Any, Mapping

COLLAPSE_SHARE = 0.25
SPATIAL_PHRASES = ("next to", "left of", "right of", "beside", "near", "between", "in front of", "behind",
                   "closest", "leftmost", "rightmost", "top", "bottom")
PLACING_VERBS = {"put", "place", "drop", "set", "leave", "store", "throw", "deposit"}
GOAL_PREPOSITIONS = {"to", "into", "onto", "toward", "towards"}
NOT_GOAL_BEFORE_TO = {"next", "close", "near"}
_TOKEN = re.compile(r"[a-z0-9]+")


def tokens_of(sentence: str) -> list[str]:
    return _TOKEN.findall(sentence.lower().replace("'", " "))


def object_phrase(sentence: str) -> list[str]:
    """The tokens before the destination phrase (module docstring)."""
    toks = tokens_of(sentence)
    end = len(toks)
    for i, tok in enumerate(toks):
        prev = toks[i - 1] if i else ""
        if (i and tok in PLACING_VERBS) or (tok in ("it", "them") and prev in ("and", "then")) or (
                tok in GOAL_PREPOSITIONS and prev not in NOT_GOAL_BEFORE_TO):
            end = i
            break
    phrase = toks[:end]
    while phrase and phrase[-1] in ("and", "then"):
        phrase = phrase[:-1]
    return phrase


def has_spatial_expression(sentence: str) -> bool:
    phrase = " " + " ".join(object_phrase(sentence)) + " "
    return any(f" {p} " in phrase for p in SPATIAL_PHRASES)


def output_diagnostics(predictions: Mapping[str, str]) -> dict[str, Any]:
    """{ref_key "<image>#<object>": sentence} → the diagnostics of the module docstring."""
    if not predictions:
        raise ValueError("output_diagnostics: no predictions")
    sentences = list(predictions.values())
    images = {key.rsplit("#", 1)[0] for key in predictions}
    distinct = len(set(sentences))
    return {
        "distinct_sentences": distinct,
        "test_objects": len(sentences),
        "test_images": len(images),
        "distinct_per_object": 100.0 * distinct / len(sentences),
        "distinct_per_image": 100.0 * distinct / len(images),
        "mean_length": sum(len(s.split()) for s in sentences) / len(sentences),
        "spatial_share": 100.0 * sum(has_spatial_expression(s) for s in sentences) / len(sentences),
        "input_independent": distinct < COLLAPSE_SHARE * len(images),
    }


def collapse_warning(run_id: str, diag: Mapping[str, Any]) -> str | None:
    """A visible warning when a run's outputs do not depend on its input, else None."""
    if not diag.get("input_independent"):
        return None
    return (f"WARNING {run_id}: {diag['distinct_sentences']} distinct sentences for {diag['test_images']} test "
            f"images ({diag['test_objects']} objects): its outputs do not depend on its input "
            f"(< {COLLAPSE_SHARE:.0%} of test images)")


DIAGNOSTIC_COLUMNS = ("distinct_sentences", "distinct_per_object", "distinct_per_image", "mean_length",
                      "dest_accuracy", "spatial_share", "best_epoch", "best_step", "stop_reason", "validations")


def diagnostics_table(df: Any) -> Any:
    """The diagnostics columns of :func:`crt_core.experiments.results.load_results` rows, one row per run, and the
    collapse warnings printed (what notebooks 03 and 04 show)."""
    cols = ["run_id"] + [c for c in DIAGNOSTIC_COLUMNS if c in df.columns]
    table = df[cols].set_index("run_id")
    if "input_independent" in df.columns:
        for _, row in df.iterrows():
            message = collapse_warning(row["run_id"], row)
            if message:
                print(message)
    return table
