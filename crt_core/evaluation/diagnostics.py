"""Output diagnostics of a run: does it say different things for different inputs, and how.

:func:`output_diagnostics` (written into every run's metrics.json by :func:`crt_core.experiments.grid.run_one`):

- ``distinct_sentences``: distinct generated sentences over the test queries (one per (image, object));
- ``distinct_per_object`` = distinct / objects, ``distinct_per_image`` = distinct / images (×100 both in
  metrics.json; :func:`diagnostics_table` shows the second as sentences per image);
- ``mean_length``: mean number of tokens (whitespace split) of the generated sentences;
- ``spatial_share``: share (×100) of sentences whose *object phrase* holds a spatial expression
  (:func:`has_spatial_expression`);
- ``repeated_colour_share``: share (×100) of sentences that write one colour word twice within one object
  description ("the silver and silver scissors"; :func:`crt_core.evaluation.fluency.repeated_colours`), a
  fluency check;
- ``input_independent``: True when distinct sentences < 25% of test images (:data:`COLLAPSE_SHARE`): the model
  says (nearly) the same thing whatever it sees. :func:`collapse_warning` turns it into a visible message: a
  NOTE for the runs given no target (:func:`target_blind`: SAT, ORT, CRT (a), (b), (d)), where it is by design, a
  WARNING for any other run.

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

from crt_core.config import ABLATIONS
from crt_core.evaluation.fluency import repeated_colour_share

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
        "repeated_colour_share": repeated_colour_share(sentences),
        "input_independent": distinct < COLLAPSE_SHARE * len(images),
    }


def target_blind(method: str, condition: str | None = "g") -> bool:
    """True for the runs that are given no target stream, so cannot know which object to name: SAT (the whole
    image only), ORT (the context regions only) and CRT (or a named CRT variant) under an ablation condition
    without x_targ, (a), (b) and (d). Their outputs collapse to one or two sentences by design, as in the paper's
    own low scores for them."""
    if method in ("sat", "ort"):
        return True
    if str(method).split("-", 1)[0] == "crt":
        return "target" not in ABLATIONS.get(condition or "g", ("target",))
    return False


def blind_reason(method: str, condition: str | None = "g") -> str:
    """Why a :func:`target_blind` run cannot depend on its target, in words."""
    if method == "sat":
        return "SAT sees the whole image only, no target"
    if method == "ort":
        return "ORT sees the context regions only, no target"
    return f"CRT condition ({condition}) has no target stream x_targ"


def collapse_warning(run_id: str, diag: Mapping[str, Any], method: str | None = None,
                     condition: str | None = None) -> str | None:
    """A visible message when a run's outputs do not depend on its input, else None. With the run's ``method``
    and ``condition``, a :func:`target_blind` run gets a NOTE saying the collapse is by design; any other
    collapsed run a WARNING."""
    if not diag.get("input_independent"):
        return None
    n = diag["distinct_sentences"]
    what = (f"{run_id}: {n} distinct sentence{'s' * (n != 1)} for {diag['test_images']} test images "
            f"({diag['test_objects']} objects): its outputs do not depend on its input "
            f"(< {COLLAPSE_SHARE:.0%} of test images)")
    if method is not None and target_blind(method, condition):
        return f"NOTE {what}; expected by design: {blind_reason(method, condition)}"
    return f"WARNING {what}"


DIAGNOSTIC_COLUMNS = ("distinct_sentences", "distinct_per_object", "distinct_per_image", "mean_length",
                      "dest_accuracy", "spatial_share", "best_epoch", "best_step", "stop_reason", "validations")
ROUNDING = {"distinct_per_object": 1, "distinct_per_image": 1, "mean_length": 1, "dest_accuracy": 1,
            "spatial_share": 1, "best_epoch": 2}


def diagnostics_table(df: Any) -> Any:
    """The diagnostics columns of :func:`crt_core.experiments.results.load_results` rows, one row per run, rounded
    for reading (:data:`ROUNDING`; ``distinct_per_image`` is shown as distinct sentences per test image, not ×100),
    and the collapse messages printed once per collapsed run (what notebooks 03 and 04 show; training prints
    none when it runs from a notebook)."""
    cols = ["run_id"] + [c for c in DIAGNOSTIC_COLUMNS if c in df.columns]
    table = df[cols].set_index("run_id").copy()
    if "distinct_per_image" in table.columns:
        table["distinct_per_image"] = table["distinct_per_image"].astype(float) / 100.0
    for col, digits in ROUNDING.items():
        if col in table.columns:
            table[col] = table[col].astype(float).round(digits)
    if "input_independent" in df.columns:
        for _, row in df.iterrows():
            message = collapse_warning(row["run_id"], row, row.get("method"), row.get("condition"))
            if message:
                print(message)
    return table
