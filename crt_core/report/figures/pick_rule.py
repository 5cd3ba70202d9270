"""The qualitative figure's pick rule (notebook 05, the paper's Fig. 5): which three test samples of a CRT run to
show, chosen by a stated rule instead of by eye, each labelled with exactly what the rule found.

- Every test (image, object) of the run gets its **per-sample CIDEr-D** against all of that object's references
  (pycocoevalcap's CIDEr-D on PTB-style tokens, document frequencies from the test references, ×100), the
  **destination parser**'s reading of the sentence, and, given the scenes, the verdict of the project's own
  **error checker** (:func:`crt_core.evaluation.error_categories.classify_output`: the paper's categories STE,
  DE, SE, MTE and O, or "correct") and the kinds of spatial referring expression the sentence uses
  (:func:`crt_core.evaluation.identification.spatial_expression_kinds`).
- A **success** is a sample the checker finds no error in (without scenes: whose parsed destination is right)
  and whose CIDEr-D is at least ``success_min`` (default: the median per-sample CIDEr-D, and above 0). The two
  successes are of two kinds: one whose target has no look-alike in its scene, and one whose target has (the
  synthetic metadata's ``ambiguous`` flag) *and* whose sentence singles it out
  (:func:`crt_core.evaluation.identification.identifies_target`); among those, a sentence with a spatial
  referring expression comes first, and the label says whether the chosen one has one. When look-alike targets
  exist but no success singles one out, that panel shows the best look-alike sample, labelled so; on data without
  look-alikes the second success is simply the next best one.
- The **failure** is a sample the checker finds an error in (without scenes: a wrong or missing destination):
  of the most serious category found (:data:`crt_core.evaluation.error_categories.PRIORITY`: STE, DE, SE, MTE,
  O), the lowest CIDEr-D. Its label names the category and the checker's reason. When the checker finds no
  error in any sample, the slot holds the lowest-CIDEr-D sample and its label says it is not a failure.
- Among candidates the highest CIDEr-D wins (the lowest for the failure), ties by key; picks come from three
  different images when possible. When no sample qualifies as a success (an under-trained smoke model), the slot
  holds the best remaining sample, labelled "best available, not a success": a label never claims more than the
  rule found.
- Labels name each pick's rank by per-sample CIDEr-D among the test samples, not the score: a single sentence's
  CIDEr-D has no fixed scale (hundreds when it repeats a reference's rare words).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from crt_core.data.records import Scene, ref_key
from crt_core.data.vocab import tokenize
from crt_core.evaluation.destination import parse_destination
from crt_core.evaluation.error_categories import CORRECT, PRIORITY, classify_output
from crt_core.evaluation.identification import identifies_target, spatial_expression_kinds
from crt_core.evaluation.metrics import cider_d
from crt_core.evaluation.target_check import synthetic_meta

LOWEST = "lowest CIDEr-D (no error found)"   # the failure slot's kind when the checker finds no error anywhere
CATEGORY_NAMES = {"STE": "serious target error", "MTE": "minor target error", "DE": "destination error",
                  "SE": "spatial expression error", "O": "other error"}


def per_sample_cider(predictions: Mapping[str, str], references: Mapping[str, Sequence[str]]) -> dict[str, float]:
    """Per-sample CIDEr-D ×100 (:func:`crt_core.evaluation.metrics.cider_d`) on PTB-style tokens (``vocab.tokenize``,
    the tokenisation the scorer applies), without starting Java."""
    keys = sorted(predictions)
    missing = [k for k in keys if k not in references]
    if missing:
        raise KeyError(f"per_sample_cider: no references for {missing[:3]}")
    cand = {k: " ".join(tokenize(predictions[k])) for k in keys}
    refs = {k: [" ".join(tokenize(r)) for r in references[k]] for k in keys}
    _, per = cider_d(cand, refs)
    return {k: 100.0 * v for k, v in zip(keys, per)}


@dataclass
class SampleVerdict:
    """What the pick rule knows about one test (image, object)."""

    key: str
    cider: float
    dest_gold: str
    dest_parsed: str | None
    ambiguous: bool
    identifies: bool | None = None    # does the sentence pick out the target alone? None: not checked
    error: str | None = None          # the checker's main cause: "correct", STE, DE, SE, MTE, O; None: not checked
    error_reason: str = ""            # the checker's reasons ("DE: names bin tr, asked for tl")
    spatial: tuple[str, ...] = ()     # the kinds of spatial referring expression the sentence uses

    @property
    def dest_ok(self) -> bool:
        return self.dest_parsed == self.dest_gold

    @property
    def failed(self) -> bool:
        """An error by the checker; without its verdict, a wrong or missing destination."""
        return self.error != CORRECT if self.error is not None else not self.dest_ok

    @property
    def image_file(self) -> str:
        return self.key.rsplit("#", 1)[0]


@dataclass
class Pick:
    """One scene of the qualitative figure."""

    key: str
    kind: str                 # "success (no look-alike)" | "success (look-alike)" | "look-alike, not identified"
    #                           | "best available" | "failure" | LOWEST (the checker finds no error anywhere)
    is_success: bool | None   # True/False for what the rule found; None for a fill-in that is neither
    label: str                # the caption shown above the panel
    cider: float
    dest_gold: str
    dest_parsed: str | None
    rank: int | None = None   # the sample's rank by per-sample CIDEr-D among ``of`` test samples (1 = highest)
    of: int | None = None
    error: str | None = None  # the checker's main cause for this sample (None: not checked)
    spatial: tuple[str, ...] = ()

    @property
    def image_file(self) -> str:
        return self.key.rsplit("#", 1)[0]

    @property
    def object_index(self) -> int:
        return int(self.key.rsplit("#", 1)[1])


def verdicts(predictions: Mapping[str, dict[str, Any]], scenes: Sequence[Scene] | None = None,
             cider: Mapping[str, float] | None = None) -> list[SampleVerdict]:
    """Per-sample verdicts of one run's predictions (``load_predictions`` rows). Given the scenes: ``ambiguous``
    from their synthetic metadata, ``identifies`` for look-alike targets, the error checker's verdict and the
    spatial expressions; ``cider`` defaults to :func:`per_sample_cider`."""
    if cider is None:
        cider = per_sample_cider({k: r["prediction"] for k, r in predictions.items()},
                                 {k: r["references"] for k, r in predictions.items()})
    where: dict[str, tuple[Scene, int]] = {ref_key(s.image_file, i): (s, i) for s in scenes or ()
                                           for i in range(len(s.objects))}
    out = []
    for k, r in sorted(predictions.items()):
        sentence = r["prediction"]
        if k not in where:
            out.append(SampleVerdict(k, float(cider[k]), r["dest_box"], parse_destination(sentence), False))
            continue
        scene, i = where[k]
        ambiguous = bool(scene.objects[i].extra.get("synthetic", {}).get("ambiguous", False))
        verdict = classify_output(sentence, scene, i, r["dest_box"])
        metas = [synthetic_meta(o.extra) for o in scene.objects]
        spatial = tuple(spatial_expression_kinds(sentence, [m or {} for m in metas]))
        out.append(SampleVerdict(k, float(cider[k]), r["dest_box"], parse_destination(sentence), ambiguous,
                                 identifies_target(sentence, scene, i) if ambiguous else None,
                                 verdict["cause"], verdict["reasons"], spatial))
    return out


def _spatial_words(v: SampleVerdict) -> str:
    if v.spatial:
        return f"with a spatial referring expression ({', '.join(v.spatial)})"
    return "with no spatial referring expression (its other words leave only the target)"


def pick_examples(items: Sequence[SampleVerdict], success_min: float | None = None) -> list[Pick]:
    """The rule of the module docstring: [success without look-alike, success with look-alike, failure]."""
    if len(items) == 0:
        raise ValueError("pick_examples: no samples")
    for v in items:
        if not np.isfinite(v.cider):
            raise ValueError(f"pick_examples: sample {v.key!r} has a non-finite CIDEr-D ({v.cider})")
    if success_min is None:
        success_min = float(np.median([v.cider for v in items]))
    best_first = sorted(items, key=lambda v: (-v.cider, v.key))
    used_keys: set[str] = set()
    used_images: set[str] = set()

    def take(candidates: list[SampleVerdict]) -> SampleVerdict | None:
        fresh = [v for v in candidates if v.key not in used_keys]
        chosen = next((v for v in fresh if v.image_file not in used_images), fresh[0] if fresh else None)
        if chosen is not None:
            used_keys.add(chosen.key)
            used_images.add(chosen.image_file)
        return chosen

    rank = {v.key: r + 1 for r, v in enumerate(best_first)}

    def describe(v: SampleVerdict) -> str:
        return (f"the sentence names bin {v.dest_parsed or 'none'} (asked {v.dest_gold}); per-sample CIDEr-D "
                f"rank {rank[v.key]:,} of {len(best_first):,}")

    def make(v: SampleVerdict, kind: str, is_success: bool | None, label: str) -> Pick:
        return Pick(v.key, kind, is_success, label, v.cider, v.dest_gold, v.dest_parsed, rank[v.key],
                    len(best_first), v.error, v.spatial)

    successes = [v for v in best_first if not v.failed and v.cider >= success_min and v.cider > 0]
    picks: list[Pick] = []
    lookalikes = [v for v in best_first if v.ambiguous]
    for want_ambiguous in (False, True):
        preferred = [v for v in successes if v.ambiguous == want_ambiguous
                     and (not want_ambiguous or v.identifies is True)]
        if want_ambiguous:      # a sentence that says where comes first: the hard case the context is for
            preferred = [v for v in preferred if v.spatial] + [v for v in preferred if not v.spatial]
        if want_ambiguous and lookalikes and not preferred:
            chosen = take(lookalikes)
            if chosen is not None:
                picks.append(make(chosen, "look-alike, not identified", False,
                                  "look-alike: no success singles its target out; best look-alike sample: "
                                  + describe(chosen)))
                continue
        chosen = take(preferred) or (None if want_ambiguous and lookalikes else take(successes))
        if chosen is not None:
            kind = "success (look-alike)" if chosen.ambiguous else "success (no look-alike)"
            unique = f", singles its target out {_spatial_words(chosen)}" if chosen.ambiguous else ""
            picks.append(make(chosen, kind, True, f"{kind}: {describe(chosen)}{unique}"))
            continue
        chosen = take(best_first)
        if chosen is None:    # fewer samples than picks
            continue
        picks.append(make(chosen, "best available", None, f"best available, not a success: {describe(chosen)}"))
    failed = [v for v in reversed(best_first) if v.failed]
    worst_kind = [c for c in PRIORITY if any(v.error == c for v in failed)]
    if worst_kind:                      # the checker's verdicts: the most serious category found first
        failed = [v for v in failed if v.error == worst_kind[0]]
    failure = take(failed)
    if failure is not None:
        cause = (f"{CATEGORY_NAMES[failure.error]} ({failure.error}; {failure.error_reason})"
                 if failure.error in CATEGORY_NAMES else "wrong or missing destination")
        picks.append(make(failure, "failure", False, f"failure, {cause}: {describe(failure)}"))
    else:
        lowest = take(list(reversed(best_first)))
        if lowest is not None:
            picks.append(make(lowest, LOWEST, None, f"lowest CIDEr-D, not a failure (no error found in any "
                                                    f"sample): {describe(lowest)}"))
    return picks
