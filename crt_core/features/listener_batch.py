"""The listener's input: one instruction about one (image, object), and a batch of them as padded tensors
from the feature store (every annotated object's pooled crop and box, the four bins' crops and boxes, the
instruction's tokens). Used by the listener's training, by reranked decoding and by the evaluation listener."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import torch
from torch import Tensor

from crt_core.data.records import DEST_CODES, Scene
from crt_core.data.vocab import Vocabulary, encode_instructions


@dataclass(frozen=True)
class ListenerExample:
    """One instruction about one (image, object): the listener must recover ``target`` and ``dest``."""

    image_file: str
    target: int          # object index in the scene
    dest: str            # "tl" | "tr" | "bl" | "br"
    sentence: str


def examples_from_scenes(scenes: Sequence[Scene]) -> list[ListenerExample]:
    """Every reference instruction of the scenes, with its object and annotated destination."""
    return [ListenerExample(s.image_file, i, o.dest_box, text) for s in scenes for i, o in enumerate(s.objects)
            for text in o.instructions]


def collate(examples: Sequence[ListenerExample], store: Any, vocab: Vocabulary) -> dict[str, Tensor]:
    """Examples → padded tensors: tokens (B, L), obj_feats (B, N, D), obj_boxes (B, N, 4), obj_mask (B, N),
    bin_feats (B, 4, D), bin_boxes (B, 4, 4), target (B,), dest (B,)."""
    feats = [store.images[e.image_file] for e in examples]
    for e, f in zip(examples, feats):
        if not 0 <= e.target < f.object_feats.shape[0]:
            raise IndexError(f"{e.image_file}: object {e.target} out of range ({f.object_feats.shape[0]} objects)")
    n = max(f.object_feats.shape[0] for f in feats)
    b, d = len(examples), feats[0].object_feats.shape[1]
    obj_feats, obj_boxes = torch.zeros(b, n, d), torch.zeros(b, n, 4)
    obj_mask = torch.zeros(b, n, dtype=torch.bool)
    for k, f in enumerate(feats):
        m = f.object_feats.shape[0]
        obj_feats[k, :m], obj_boxes[k, :m], obj_mask[k, :m] = f.object_feats, f.object_boxes, True
    return {"tokens": encode_instructions(vocab, [e.sentence for e in examples]),
            "obj_feats": obj_feats, "obj_boxes": obj_boxes, "obj_mask": obj_mask,
            "bin_feats": torch.stack([f.bin_feats for f in feats]).float(),
            "bin_boxes": torch.stack([f.bin_boxes for f in feats]).float(),
            "target": torch.tensor([e.target for e in examples], dtype=torch.long),
            "dest": torch.tensor([DEST_CODES.index(e.dest) for e in examples], dtype=torch.long)}


def listener_inputs(batch: dict[str, Tensor]) -> tuple[Tensor, ...]:
    return tuple(batch[k] for k in ("tokens", "obj_feats", "obj_boxes", "obj_mask", "bin_feats", "bin_boxes"))
