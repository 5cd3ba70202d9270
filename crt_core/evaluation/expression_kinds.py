"""Per kind of spatial referring expression, how often a run writes it and how often it is true, beside the
references' own shares.

The kinds are those of :func:`crt_core.evaluation.identification.spatial_expression_kinds`: the **source bin**
(rule 2: "the red can in the bottom left box"), a **position** (rule 3: "the left red can") and a **neighbour**
(rule 4: "the red can next to the yellow bottle"); one sentence may use several.
:func:`expression_kind_scores` gives, over one prediction per (image, object), for each kind ``<k>`` (``source_bin``,
``position``, ``neighbour``):

- ``kind_<k>_written_lookalike`` / ``kind_<k>_written_other``: the share (×100) of the sentences for look-alike
  targets (:mod:`crt_core.evaluation.disambiguation`'s split: a target that shares its category and colours with
  another object of the scene) and for the others that write that kind;
- ``kind_<k>_true``: of the sentences (all targets) that write it, the share whose expression of that kind holds
  for the target (:func:`~crt_core.evaluation.identification.spatial_expression_verdicts` finds it true), so the
  per-kind counterpart of :mod:`~crt_core.evaluation.disambiguation`'s ``spatial_true_share``;
- ``reference_kind_<k>_written_lookalike``, ``reference_kind_<k>_written_other``, ``reference_kind_<k>_true``:
  the same over every reference instruction of the same objects (as
  :func:`~crt_core.evaluation.identification.identification_scores` reports the references' share), the target
  to compare a run with;
- ``expression_kinds_status``: "ok: ..." or "n/a: ..." with the reason.

A share is None where nothing is counted: no target of that group, or no sentence of that kind to check; all are
None on data without synthetic metadata (the real PFN-PIC). Each ``kind_<k>_written_lookalike`` × the look-alike
targets / 100 is :func:`~crt_core.evaluation.disambiguation.disambiguation_scores`' count ``spatial_kind_<k>``.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from crt_core.data.records import Scene, ref_key
from crt_core.errors import UnknownKey
from crt_core.evaluation.disambiguation import KINDS
from crt_core.evaluation.identification import spatial_expression_verdicts
from crt_core.evaluation.target_check import synthetic_meta

GROUPS = ("lookalike", "other")


def kind_key(kind: str, what: str, references: bool = False) -> str:
    """The metrics key of one per-kind share: ``kind_position_written_lookalike``, ``reference_kind_neighbour_true``
    (``what`` is ``written_lookalike``, ``written_other`` or ``true``)."""
    return ("reference_" if references else "") + f"kind_{kind.replace(' ', '_')}_{what}"


KIND_KEYS = tuple(kind_key(k, what, ref) for ref in (False, True) for k in KINDS
                  for what in ("written_lookalike", "written_other", "true"))


def _share(flags: Sequence[bool]) -> float | None:
    """The share (×100) of True among ``flags``, None when there are none."""
    return 100.0 * sum(flags) / len(flags) if flags else None


class KindTally:
    """Per kind, which sentences write it (per look-alike / other group) and, of those, whether it holds."""

    def __init__(self) -> None:
        self.written: dict[tuple[str, str], list[bool]] = {(k, g): [] for k in KINDS for g in GROUPS}
        self.true: dict[str, list[bool]] = {k: [] for k in KINDS}

    def add(self, verdicts: Mapping[str, str | None], lookalike: bool) -> None:
        """Count one sentence by its :func:`spatial_expression_verdicts` (kind → None when true, else a reason)."""
        group = GROUPS[0] if lookalike else GROUPS[1]
        for k in KINDS:
            self.written[(k, group)].append(k in verdicts)
            if k in verdicts:
                self.true[k].append(verdicts[k] is None)

    def shares(self, references: bool = False) -> dict[str, float | None]:
        """The shares of the module docstring, keyed by :func:`kind_key`."""
        out: dict[str, float | None] = {}
        for k in KINDS:
            for g in GROUPS:
                out[kind_key(k, f"written_{g}", references)] = _share(self.written[(k, g)])
            out[kind_key(k, "true", references)] = _share(self.true[k])
        return out


def expression_kind_scores(predictions: Mapping[str, str], scenes: Sequence[Scene]) -> dict[str, Any]:
    """{ref_key: sentence} over ``scenes`` → the per-kind shares of the module docstring, for the predictions and
    for the references of the same objects. Keys outside the scenes raise :class:`UnknownKey`."""
    by_key = {ref_key(s.image_file, i): (s, i) for s in scenes for i in range(len(s.objects))}
    missing = [k for k in predictions if k not in by_key]
    if missing:
        raise UnknownKey(f"predictions for (image, object) keys not in the scenes: {missing[:5]}")
    outputs, refs = KindTally(), KindTally()
    targets, references = {True: 0, False: 0}, {True: 0, False: 0}     # look-alike? → count
    for key, sentence in predictions.items():
        scene, i = by_key[key]
        metas = [synthetic_meta(o.extra) for o in scene.objects]
        if any(m is None for m in metas):
            return {**{k: None for k in KIND_KEYS},
                    "expression_kinds_status": "n/a: the scenes carry no synthetic metadata"}
        look = bool(metas[i].get("ambiguous"))
        boxes = [o.bbox for o in scene.objects]
        outputs.add(spatial_expression_verdicts(sentence, metas, boxes, i), look)
        for text in scene.objects[i].instructions:
            refs.add(spatial_expression_verdicts(text, metas, boxes, i), look)
        targets[look] += 1
        references[look] += len(scene.objects[i].instructions)
    status = (f"ok: {targets[True]} look-alike and {targets[False]} other targets, {references[True]} and "
              f"{references[False]} references" if predictions else "n/a: no predictions")
    return {**outputs.shares(), **refs.shares(references=True), "expression_kinds_status": status}
