"""Does a run single out look-alike targets, and how: the disambiguation diagnostics of every run.

The paper's thesis is that CRT writes a spatial referring expression where a look-alike is in the scene ("the
blue flip-flop next to the white cup"). A *look-alike target* shares its category and colours with another object
of the scene (the synthetic generator records it, ``SceneObject.extra["synthetic"]["ambiguous"]``); the checks run
the sentence against the scene as :mod:`crt_core.evaluation.identification` does. :func:`disambiguation_scores`
gives, over one prediction per (image, object) (beam output or one sample each):

- ``spatial_share_lookalike`` / ``spatial_share_other``: the share (×100) of sentences with a spatial expression
  for look-alike targets and for the others. A sentence has one when its object phrase holds a spatial phrase
  (:func:`crt_core.evaluation.diagnostics.has_spatial_expression`) or it uses a kind the checker reads
  (:func:`~crt_core.evaluation.identification.spatial_expression_kinds`: "the left red can", a source bin), so
  this is broader than the run-level ``spatial_share``;
  and ``spatial_ratio``, their quotient (None when the others' share is 0): a model that has learnt *when* one is
  needed writes it far more often for look-alikes;
- ``spatial_kind_source_bin`` / ``spatial_kind_position`` / ``spatial_kind_neighbour``: how many look-alike
  sentences use each kind (:func:`~crt_core.evaluation.identification.spatial_expression_kinds`);
- ``spatial_true_share``: of the sentences (all targets) whose expressions are checkable, the share whose every
  spatial expression holds for the target (:func:`~crt_core.evaluation.identification.false_spatial_expressions`
  finds none false): true direction and true landmark;
- ``description_fits_lookalike``: the share of look-alike sentences whose description fits the target itself
  (without it no spatial phrase can help);
- ``lookalike_targets`` / ``other_targets``: the counts behind the shares.

The same split per kind, as shares written and true, with the references' own, is
:func:`crt_core.evaluation.expression_kinds.expression_kind_scores`.

All shares are None, with ``disambiguation_status`` saying why, on data without synthetic metadata (the real
PFN-PIC) or without look-alike targets.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from crt_core.data.records import Scene, ref_key
from crt_core.errors import UnknownKey
from crt_core.evaluation.diagnostics import has_spatial_expression
from crt_core.evaluation.identification import describes_target, false_spatial_expressions, spatial_expression_kinds
from crt_core.evaluation.target_check import synthetic_meta

KINDS = ("source bin", "position", "neighbour")


def is_spatial(sentence: str, metas: Sequence[Mapping[str, Any]]) -> bool:
    """Whether a sentence carries a spatial expression for its target, by the rule of the module docstring."""
    return bool(spatial_expression_kinds(sentence, metas)) or has_spatial_expression(sentence)


def spatial_lookalike_references(scenes: Sequence[Scene]) -> list[tuple[Scene, int, str]]:
    """(scene, object index, instruction) for every reference of a look-alike target that carries a spatial
    expression: the sentences a listener must resolve to reward identification."""
    out = []
    for scene in scenes:
        metas = [synthetic_meta(o.extra) for o in scene.objects]
        if any(m is None for m in metas):
            continue
        for i, obj in enumerate(scene.objects):
            if metas[i].get("ambiguous"):
                out += [(scene, i, text) for text in obj.instructions if is_spatial(text, metas)]
    return out


def _kind_key(kind: str) -> str:
    return "spatial_kind_" + kind.replace(" ", "_")


def _share(flags: Sequence[bool]) -> float | None:
    return 100.0 * sum(flags) / len(flags) if flags else None


def disambiguation_scores(predictions: Mapping[str, str], scenes: Sequence[Scene]) -> dict[str, Any]:
    """{ref_key: sentence} over ``scenes`` → the diagnostics of the module docstring."""
    by_key = {ref_key(s.image_file, i): (s, i) for s in scenes for i in range(len(s.objects))}
    missing = [k for k in predictions if k not in by_key]
    if missing:
        raise UnknownKey(f"predictions for (image, object) keys not in the scenes: {missing[:5]}")
    spatial = {True: [], False: []}                    # look-alike? → has a spatial expression, per sentence
    kinds = {k: 0 for k in KINDS}
    true_flags, fits = [], []
    for key, sentence in predictions.items():
        scene, i = by_key[key]
        metas = [synthetic_meta(o.extra) for o in scene.objects]
        if any(m is None for m in metas):
            return {"spatial_share_lookalike": None, "spatial_share_other": None, "spatial_ratio": None,
                    **{_kind_key(k): None for k in KINDS}, "spatial_true_share": None, "description_fits_lookalike": None,
                    "lookalike_targets": 0, "other_targets": 0,
                    "disambiguation_status": "n/a: the scenes carry no synthetic metadata"}
        look = bool(metas[i].get("ambiguous"))
        used = spatial_expression_kinds(sentence, metas)
        spatial[look].append(is_spatial(sentence, metas))
        if used:
            true_flags.append(not false_spatial_expressions(sentence, metas, [o.bbox for o in scene.objects], i))
        if look:
            for k in used:
                kinds[k] += 1
            fits.append(describes_target(sentence, metas, i))
    look_share, other_share = _share(spatial[True]), _share(spatial[False])
    return {"spatial_share_lookalike": look_share, "spatial_share_other": other_share,
            "spatial_ratio": look_share / other_share if look_share is not None and other_share else None,
            **{_kind_key(k): n for k, n in kinds.items()}, "spatial_true_share": _share(true_flags),
            "description_fits_lookalike": _share(fits),
            "lookalike_targets": len(spatial[True]), "other_targets": len(spatial[False]),
            "disambiguation_status": (f"ok: {len(spatial[True])} look-alike and {len(spatial[False])} other "
                                      f"targets" if spatial[True] else "n/a: no look-alike targets")}
