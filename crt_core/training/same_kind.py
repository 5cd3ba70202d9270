"""Same-kind labels for the pairwise objective of ``model.crt.relations="learned"`` (:mod:`crt_core.models.relations`),
read from what the real PFN-PIC also has: each object's own instructions.

An object's kind is the (category, colours) its instructions name most often, parsed as the target checker
parses a target phrase (:func:`crt_core.evaluation.target_check.find_target_noun` and ``colours_before``); the
synthetic generator's metadata is never read, so the same labels exist for the real data. Two regions are the
same kind when their objects' kinds are equal. A context detection takes the kind of the annotated object it
overlaps (IoU >= :data:`~crt_core.models.relations.OWN_DETECTION_IOU`), and none when it overlaps none.

- :func:`object_kind`, :func:`kind_table`: the labels;
- :func:`region_kinds`: the kind of each region slot of a sample (the batches' ``region_kinds``,
  :mod:`crt_core.training.labelled_batches`);
- :func:`same_kind_auc`: the held-out AUC of a model's same-kind scores over the object pairs of each image
  (:func:`rank_auc`, the rank-sum AUC it and the plan threshold use).
"""
from __future__ import annotations

from collections import Counter
from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor

from crt_core.data.records import Scene, SceneObject
from crt_core.evaluation.target_check import colours_before, find_target_noun, tokens_of
from crt_core.models.base import ROLE_CONTEXT, ROLE_TARGET
from crt_core.models.relations import OWN_DETECTION_IOU, UNLABELLED, box_iou_matrix

Kind = tuple[str, tuple[str, ...]]


def object_kind(obj: SceneObject) -> Kind | None:
    """The (category, sorted colours) most of the object's instructions name for their target; ties go to the
    kind named first. None when no instruction names a category."""
    counts: Counter[Kind] = Counter()
    for sentence in obj.instructions:
        tokens = tokens_of(sentence)
        found = find_target_noun(tokens)
        if found is None or found[2] is None:
            continue
        colours, _ = colours_before(tokens, found[0])
        counts[(found[2], tuple(sorted(set(colours))))] += 1
    return counts.most_common(1)[0][0] if counts else None


def kind_table(scenes: Sequence[Scene]) -> tuple[dict[str, list[int]], list[Kind]]:
    """image file → one kind id per object (UNLABELLED where none), and the kinds in id order."""
    ids: dict[Kind, int] = {}
    table: dict[str, list[int]] = {}
    for scene in scenes:
        row = []
        for obj in scene.objects:
            kind = object_kind(obj)
            row.append(UNLABELLED if kind is None else ids.setdefault(kind, len(ids)))
        table[scene.image_file] = row
    return table, list(ids)


def region_kinds(boxes: Tensor, roles: Tensor, object_boxes: Tensor, object_kinds: Sequence[int]) -> Tensor:
    """One sample's slots → their kind ids: boxes (R, 4), roles (R,), the image's object boxes (n, 4) and kinds
    (n,) → (R,) long; target and context slots take the kind of the object they overlap best (IoU >=
    OWN_DETECTION_IOU), every other slot UNLABELLED."""
    out = torch.full((boxes.shape[0],), UNLABELLED, dtype=torch.long)
    if object_boxes.shape[0] == 0:
        return out
    iou = box_iou_matrix(boxes.float(), object_boxes.float())                   # (R, n)
    best, which = iou.max(dim=1)                                                 # (R,)
    kinds = torch.as_tensor(list(object_kinds), dtype=torch.long)[which]
    labelled = ((roles == ROLE_TARGET) | (roles == ROLE_CONTEXT)) & (best >= OWN_DETECTION_IOU)
    return torch.where(labelled, kinds, out)


def rank_auc(labels: np.ndarray, scores: np.ndarray) -> float:
    """Area under the ROC curve by the rank-sum formula (ties share their mean rank); NaN with one class."""
    pos, neg = int(labels.sum()), int((~labels).sum())
    if pos == 0 or neg == 0:
        return float("nan")
    order = scores.argsort(kind="mergesort")
    ranks = np.empty(len(scores))
    ranks[order] = np.arange(1, len(scores) + 1)
    for value in np.unique(scores):            # average the ranks of tied scores
        tied = scores == value
        if tied.sum() > 1:
            ranks[tied] = ranks[tied].mean()
    return float((ranks[labels].sum() - pos * (pos + 1) / 2) / (pos * neg))


@torch.no_grad()
def same_kind_auc(model: Any, store: Any, scenes: Sequence[Scene]) -> dict[str, Any]:
    """The held-out AUC of the model's same-kind embedding over every ordered pair of distinct labelled objects of
    the same image (the pairs a look-alike needs), labels from :func:`object_kind`: {"auc", "pairs",
    "positives"}. Raises ValueError for a model without a learned relation."""
    relation = getattr(getattr(model, "crb", None), "relation", None)
    if relation is None or relation.embedding is None:
        raise ValueError("same_kind_auc: the model has no learned same-kind embedding (model.crt.relations='learned')")
    kinds, _ = kind_table(scenes)
    labels, scores = [], []
    for scene in scenes:
        k = torch.as_tensor(kinds[scene.image_file])
        keep = k >= 0
        if int(keep.sum()) < 2:
            continue
        feats = store.images[scene.image_file].object_feats[keep].float()       # (n, D)
        e = relation.embedding.embed(feats.to(next(model.parameters()).device))
        logits = relation.embedding.pair_logits(e, e).cpu()                     # (n, n)
        same = k[keep][:, None] == k[keep][None, :]
        off = ~torch.eye(len(feats), dtype=torch.bool)
        labels.append(same[off].numpy())
        scores.append(logits[off].numpy())
    if not labels:
        return {"auc": float("nan"), "pairs": 0, "positives": 0}
    y, s = np.concatenate(labels), np.concatenate(scores)
    return {"auc": rank_auc(y, s), "pairs": int(len(y)), "positives": int(y.sum())}
