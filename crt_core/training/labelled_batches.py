"""Training batches that carry the labels of this repository's auxiliary objectives, read from the data itself:

- ``region_kinds`` (B, R) for the pairwise same-kind objective of ``model.crt.relations="learned"``
  (:mod:`crt_core.training.same_kind`: each object's kind from its own instructions);
- ``plan_labels`` (B,) for the spatial plan of ``model.crt.spatial_plan`` (:mod:`crt_core.models.spatial_plan`):
  1 when the instruction the sample is teacher-forced on uses a spatial referring expression for its target
  (source bin, position or neighbour, as :func:`crt_core.evaluation.identification.spatial_expression_kinds`
  reads the text; the scene's metadata is not passed, so the label exists for the real data too).

:func:`labelled_store` wraps a run's feature store when its model config needs either, and returns the store
itself otherwise, so the faithful runs' batches are unchanged.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch

from crt_core.config import ModelConfig
from crt_core.data.records import Sample, Scene
from crt_core.evaluation.identification import plan_label  # re-exported: the plan's text label lives there
from crt_core.models.base import CaptionModel, FeatureBatch
from crt_core.training.same_kind import kind_table, rank_auc, region_kinds


class LabelledStore:
    """A feature store whose batches also carry ``region_kinds`` (``kinds``) and/or ``plan_labels`` (``plans``).
    ``store`` is a :class:`crt_core.features.FeatureStore`; every scene of ``scenes`` must be in it."""

    def __init__(self, store: Any, scenes: Sequence[Scene], kinds: bool, plans: bool) -> None:
        if not (kinds or plans):
            raise ValueError("LabelledStore: nothing to label (kinds and plans both off)")
        self.store = store
        self.scenes = {s.image_file: s for s in scenes}
        missing = [name for name in self.scenes if name not in store]
        if missing:
            raise KeyError(f"LabelledStore: images {missing[:3]} have no features in the store")
        self.kinds = kind_table(scenes)[0] if kinds else None
        self.plans = plans

    def __contains__(self, image_file: str) -> bool:
        return image_file in self.store

    @property
    def has_grid(self) -> bool:
        return bool(getattr(self.store, "has_grid", False))

    def _scene(self, sample: Sample) -> Scene:
        scene = self.scenes.get(sample.image_file)
        if scene is None:
            raise KeyError(f"sample {sample}: image {sample.image_file!r} is not among the labelled scenes")
        return scene

    def batch(self, samples: Sequence[Sample], with_grid: bool | None = None) -> FeatureBatch:
        scenes = [self._scene(s) for s in samples]
        out = self.store.batch(samples) if with_grid is None else self.store.batch(samples, with_grid=with_grid)
        if self.kinds is not None:
            out.region_kinds = torch.stack([                                        # (B, R)
                region_kinds(out.region_boxes[b], out.region_roles[b],
                             self.store.images[s.image_file].object_boxes, self.kinds[s.image_file])
                for b, s in enumerate(samples)])
        if self.plans:
            labels = []
            for s, scene in zip(samples, scenes):
                try:
                    labels.append(plan_label(scene.objects[s.object_index].instructions[s.instruction_index]))
                except IndexError:
                    raise KeyError(f"sample {s}: object_index/instruction_index out of range") from None
            out.plan_labels = torch.tensor(labels, dtype=torch.long)                # (B,)
        return out


def labelled_store(store: Any, scenes: Sequence[Scene], model_cfg: ModelConfig) -> Any:
    """The training feature source of a run: ``store`` wrapped in a :class:`LabelledStore` when the model has an
    auxiliary objective that needs labels, else ``store`` itself."""
    kinds, plans = model_cfg.crt.relations == "learned", bool(model_cfg.crt.spatial_plan)
    return LabelledStore(store, scenes, kinds=kinds, plans=plans) if (kinds or plans) else store


PLAN_THRESHOLD_RULES = ("rate", "balanced")


@torch.no_grad()
def plan_threshold_on_valid(model: CaptionModel, store: Any, scenes: Sequence[Scene], batch_size: int = 128,
                            rule: str = "rate") -> dict[str, Any]:
    """The plan threshold τ, chosen over the plan head's own probabilities on the valid references, with the
    head's balanced accuracy (TPR + TNR) / 2 at τ, its AUC and the counts. Labels come from the references' text
    (:func:`plan_label`), never from the identification checker; the scene is each reference's own.

    - ``rule="rate"`` (the default): the model plans a spatial expression as often as the valid references carry
      one, τ making the share of references with P > τ closest to the share labelled 1. The balanced optimum is
      flat, so where it falls wanders from seed to seed (measured: docs/decisions.md).
    - ``rule="balanced"``: the most balanced accuracy (the rule of the first look-alike experiments).

    ValueError for a model without a plan, a split with one class only or an unknown rule."""
    if model.plan is None:
        raise ValueError("plan_threshold_on_valid: the model has no spatial plan (model.crt.spatial_plan)")
    if rule not in PLAN_THRESHOLD_RULES:       # before the encoder runs
        raise ValueError(f"plan_threshold_on_valid: rule must be one of {PLAN_THRESHOLD_RULES}, got {rule!r}")
    samples = [Sample(s.image_file, oi, ii) for s in scenes for oi, o in enumerate(s.objects)
               for ii in range(len(o.instructions))]
    labels = np.array([plan_label(text) for s in scenes for o in s.objects for text in o.instructions], dtype=bool)
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    try:
        probs = np.concatenate([torch.sigmoid(model.encode(store.batch(samples[i:i + batch_size]).to(device))
                                              ["plan_logit"]).cpu().numpy()
                                for i in range(0, len(samples), batch_size)])
    finally:
        model.train(was_training)
    return choose_plan_threshold(probs, labels, rule)


def choose_plan_threshold(probs: np.ndarray, labels: np.ndarray, rule: str = "rate") -> dict[str, Any]:
    """τ from the plan probabilities (n,) and the text labels (n,) bool of the same references, by ``rule``
    (:func:`plan_threshold_on_valid`), with the balanced accuracy at τ, the planned and labelled shares, the AUC and
    the counts. Ties go to the smaller τ."""
    if rule not in PLAN_THRESHOLD_RULES:
        raise ValueError(f"plan_threshold_on_valid: rule must be one of {PLAN_THRESHOLD_RULES}, got {rule!r}")
    labels = np.asarray(labels, dtype=bool)
    probs = np.asarray(probs, dtype=float)
    if probs.shape != labels.shape or probs.ndim != 1:
        raise ValueError(f"plan_threshold_on_valid: {probs.shape} probabilities for {labels.shape} labels")
    if not np.isfinite(probs).all():
        raise ValueError("plan_threshold_on_valid: the plan head gave a non-finite probability")
    pos, neg = int(labels.sum()), int((~labels).sum())
    if pos == 0 or neg == 0:
        raise ValueError(f"plan_threshold_on_valid: {pos} references with a spatial expression and {neg} without; "
                         f"need both")

    def balanced(t: float) -> float:
        said = probs > t
        return float(0.5 * (said[labels].mean() + (~said[~labels]).mean()))

    candidates = [float(t) for t in np.unique(probs) if 0.0 < t < 1.0] or [0.5]
    if rule == "balanced":
        best_t = max(candidates, key=lambda t: (balanced(t), -t))
    else:
        rate = pos / len(labels)
        best_t = min(candidates, key=lambda t: (abs(float((probs > t).mean()) - rate), t))
    return {"threshold": best_t, "rule": rule, "balanced_accuracy": balanced(best_t),
            "planned_share": float((probs > best_t).mean()), "labelled_share": pos / len(labels),
            "auc": rank_auc(labels, probs), "references": len(labels), "with_spatial": pos}
