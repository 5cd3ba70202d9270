"""What the encoder knows about the target: linear probes on its target slot (a diagnostic of issue-style
questions such as "does the encoder know that a look-alike is in the scene?").

:func:`target_slot_states` runs CRT's encoder (the CRB and the box-attention layers) on one query per (image,
object) and keeps the output at the target's slot (slot 0: regions are ordered [target, destination, context];
the model must see the target stream). :func:`linear_probe` fits a multinomial logistic regression on the train
split's states (full batch, L2, Adam; standardised features) and reports its **balanced accuracy** on another split
(the mean per-class recall; chance = 1 / classes), so a rare class cannot be won by always saying the common one.

The labels come from the synthetic metadata: ``lookalike`` (the target shares category and colours with another
object of its scene) and, as the positive control, ``category``. A probe at chance on the first while far above
it on the control says the encoder carries the target's identity but not the scene's ambiguity.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor

from crt_core.data.records import Scene
from crt_core.evaluation.target_check import synthetic_meta
from crt_core.models.base import CaptionModel
from crt_core.training.validation import object_queries

LABELS: dict[str, Callable[[dict[str, Any]], Any]] = {
    "lookalike": lambda meta: bool(meta.get("ambiguous")),
    "category": lambda meta: meta.get("category"),
}


def target_slot_states(model: CaptionModel, data: Any, scenes: Sequence[Scene], batch_size: int = 64) -> Tensor:
    """(objects, d): the encoder output at the target slot for every (image, object) of ``scenes``, in
    :func:`crt_core.training.validation.object_queries` order."""
    if "target" not in getattr(model.config, "streams", ()):
        raise ValueError(f"encoder probe: the model sees no target stream (streams {model.config.streams})")
    model.eval()
    out = []
    with torch.no_grad():
        queries = object_queries(scenes)
        for start in range(0, len(queries), batch_size):
            state = model.encode(data.store.batch(queries[start: start + batch_size]))
            out.append(state["memory"][:, 0].float())                                  # (B, d)
    return torch.cat(out)


def labels_of(scenes: Sequence[Scene], name: str) -> list[Any]:
    """The label ``name`` (:data:`LABELS`) of every (image, object), in ``object_queries`` order."""
    by_name = {s.image_file: s for s in scenes}
    out = []
    for q in object_queries(scenes):
        meta = synthetic_meta(by_name[q.image_file].objects[q.object_index].extra)
        if meta is None:
            raise ValueError(f"{q.image_file}: object {q.object_index} has no synthetic metadata; the probe's "
                             "labels need it")
        out.append(LABELS[name](meta))
    return out


def balanced_accuracy(pred: Tensor, gold: Tensor, n_classes: int) -> float:
    """Mean recall over the classes present in ``gold`` (×100); gold −1 (a class the probe never saw) is one more
    class, whose recall is 0."""
    recalls = [float((pred[gold == c] == c).float().mean()) for c in range(n_classes) if bool((gold == c).any())]
    if bool((gold == -1).any()):
        recalls.append(0.0)
    return 100.0 * sum(recalls) / len(recalls)


def linear_probe(train_x: Tensor, train_y: Sequence[Any], test_x: Tensor, test_y: Sequence[Any], steps: int = 300,
                 lr: float = 0.05, weight_decay: float = 1e-3, seed: int = 0) -> dict[str, Any]:
    """Logistic regression on (train_x, train_y) → {"balanced_accuracy" (test), "train_balanced_accuracy",
    "classes", "chance"} (×100). Test labels unseen in train count as errors."""
    classes = sorted(set(train_y), key=str)
    if len(classes) < 2:
        raise ValueError(f"linear_probe: the train labels hold {len(classes)} class(es) ({classes}); a probe needs "
                         "at least two")
    if len(train_y) != train_x.shape[0] or len(test_y) != test_x.shape[0]:
        raise ValueError(f"linear_probe: {train_x.shape[0]} / {test_x.shape[0]} states but {len(train_y)} / "
                         f"{len(test_y)} labels")
    index = {c: i for i, c in enumerate(classes)}
    mean, std = train_x.mean(0), train_x.std(0).clamp(min=1e-6)
    xtr, xte = (train_x - mean) / std, (test_x - mean) / std
    ytr = torch.tensor([index[c] for c in train_y])
    yte = torch.tensor([index.get(c, -1) for c in test_y])
    generator = torch.Generator().manual_seed(seed)
    weight = (torch.randn(xtr.shape[1], len(classes), generator=generator) * 0.01).requires_grad_()
    bias = torch.zeros(len(classes), requires_grad=True)
    optimizer = torch.optim.Adam([weight, bias], lr=lr, weight_decay=weight_decay)
    for _ in range(steps):
        optimizer.zero_grad()
        torch.nn.functional.cross_entropy(xtr @ weight + bias, ytr).backward()
        optimizer.step()
    with torch.no_grad():
        return {"balanced_accuracy": balanced_accuracy((xte @ weight + bias).argmax(1), yte, len(classes)),
                "train_balanced_accuracy": balanced_accuracy((xtr @ weight + bias).argmax(1), ytr, len(classes)),
                "classes": len(classes), "chance": 100.0 / len(classes)}
