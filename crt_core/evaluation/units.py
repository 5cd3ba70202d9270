"""Scoring units: which generated sentence is scored against which references (docs/design.md §1, "Scoring unit").

The paper speaks of "generated sentences for 898 samples of the test set" but does not say whether a sentence
was scored against its own instruction or against all of its object's instructions, so both units exist:

- ``object`` (the default): one sample per test (image, object), its sentence scored against **all** the
  object's instructions (``"12.png#3"`` → every instruction of object 3 of image 12).
- ``instruction``: one sample per test instruction, scored against **that instruction alone** (the literal
  reading of "898 samples"). The model's input is the same for every instruction of one object (image, target
  box, context), so the generated sentence is the object's sentence, repeated for each of its instructions;
  the samples are keyed ``"12.png#3@k"`` (k = the instruction's index in the object's list).

The unit changes the scores, not only their spread: CIDEr-D averages over the references and takes its
document frequencies from the scored samples, and BLEU-4 / METEOR / SPICE match against the pooled references,
so a sentence equal to one instruction scores higher on that instruction alone than against all of them.
:func:`score_in_unit` is the one entry point; ``crt evaluate --unit`` and
:func:`crt_core.experiments.grid.run_one` both call it.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from crt_core.errors import UserError
from crt_core.evaluation.metrics import METRIC_KEYS, MetricsInputError

UNITS: tuple[str, ...] = ("object", "instruction")
INSTRUCTION_SEPARATOR = "@"
ScoreFn = Callable[[Mapping[str, str], Mapping[str, Sequence[str]]], Mapping[str, float]]


def check_unit(unit: str) -> str:
    if unit not in UNITS:
        raise UserError(f"scoring unit must be one of {UNITS}, got {unit!r}")
    return unit


def instruction_key(object_key: str, k: int) -> str:
    """``"12.png#3", 1`` → ``"12.png#3@1"``: the sample id of one instruction of an object."""
    return f"{object_key}{INSTRUCTION_SEPARATOR}{k}"


def unit_samples(predictions: Mapping[str, str], references: Mapping[str, Sequence[str]], unit: str = "object"
                 ) -> tuple[dict[str, str], dict[str, list[str]]]:
    """(candidates, references) to score in ``unit`` from one sentence per object key and the object's
    instructions. ``instruction`` gives ``sum(len(refs))`` samples with one reference each.

    Raises :class:`MetricsInputError` naming the key when a prediction has no references (or the reverse)."""
    check_unit(unit)
    missing = [k for k in predictions if k not in references]
    extra = [k for k in references if k not in predictions]
    if missing or extra:
        raise MetricsInputError(f"predictions and references differ: {len(missing)} prediction key(s) without "
                                f"references (e.g. {missing[:3]}), {len(extra)} reference key(s) without a "
                                f"prediction (e.g. {extra[:3]})")
    if unit == "object":
        return dict(predictions), {k: list(references[k]) for k in predictions}
    cands: dict[str, str] = {}
    refs: dict[str, list[str]] = {}
    for key, sentence in predictions.items():
        if isinstance(references[key], str) or len(references[key]) == 0:
            raise MetricsInputError(f"references[{key!r}]: expected a non-empty list of instructions")
        for k, ref in enumerate(references[key]):
            cands[instruction_key(key, k)] = sentence
            refs[instruction_key(key, k)] = [ref]
    return cands, refs


def score_in_unit(predictions: Mapping[str, str], references: Mapping[str, Sequence[str]], unit: str,
                  score_fn: ScoreFn) -> dict[str, Any]:
    """Score one sentence per object key in ``unit`` with ``score_fn`` (e.g. ``Scorer().score``):
    ``{"BLEU4", "ROUGE-L", "METEOR", "CIDEr-D", "SPICE" (None when NaN or not computed), "samples": N,
    "spice_status"}``, the metrics on the paper's ×100 scale."""
    cands, refs = unit_samples(predictions, references, unit)
    result = score_fn(cands, refs)
    values = dict(result.items())
    out: dict[str, Any] = {}
    for name in METRIC_KEYS:
        value = values.get(name)
        out[name] = None if value is None or (isinstance(value, float) and math.isnan(value)) else float(value)
    out["samples"] = len(cands)
    out["spice_status"] = getattr(result, "spice_status", None)
    return out
