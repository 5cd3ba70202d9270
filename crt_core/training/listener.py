"""Training, scoring and loading the listeners (comprehension models, :mod:`crt_core.models.listener`).

A listener answers what BLEU and CIDEr cannot: *is a generated instruction unambiguous?* The paper's stated
desired behaviour is an instruction that identifies the target among look-alikes and names the bin (Kambara &
Sugiura 2021, section I). The loss is the sum of the target's and the destination's cross-entropies; training is
seeded Adam on reference instructions (every (image, object, instruction)).

Two listeners are trained here, and kept apart:

- the **evaluation** listener (seed 0; :mod:`crt_core.experiments.listener_runs` trains it once per profile and
  scores every run with it);
- the **reranking** listener used inside decoding (:mod:`crt_core.decoding.rerank`): train split only, another
  seed (:data:`RERANK_LISTENER_SEED`), so that scoring reranked output with the evaluation listener is not
  self-confirming; :func:`check_listeners_independent` enforces both.

Files: ``listener.pt`` (weights, config, the vocabulary's tokens, meta) beside a ``report.json``.
"""
from __future__ import annotations

import hashlib
import json
import warnings
from dataclasses import asdict
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from tqdm.auto import tqdm

from crt_core.data.loading import load_scenes
from crt_core.data.records import DEST_CODES
from crt_core.data.vocab import Vocabulary
from crt_core.features.listener_batch import ListenerExample, collate, examples_from_scenes, listener_inputs
from crt_core.models.listener import Listener, ListenerConfig
from crt_core.stage_timing import LISTENER, stage
from crt_core.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint


def examples_from_augmented(data_dir: str | Path, images: set[str] | None = None,
                            split: str = "train") -> list[ListenerExample]:
    """The generated instructions of a ``crt augment`` folder, mapped back to the source object
    (``generated.source_object``); only ``images`` when given (e.g. the train split, never valid/test)."""

    with warnings.catch_warnings():   # an image whose every query was filtered out is an empty line, not news
        warnings.filterwarnings("ignore", message=".*empty list: this image gives no samples")
        scenes = load_scenes(data_dir, split)
    out = []
    for scene in scenes:
        if images is not None and scene.image_file not in images:
            continue
        for j, obj in enumerate(scene.objects):
            meta = obj.extra.get("generated")
            if not isinstance(meta, dict) or not isinstance(meta.get("source_object"), int):
                raise ValueError(f"{scene.source}: line {scene.line}: field 'objects[{j}].generated.source_object':"
                                 f" missing (not a crt augment export)")
            out += [ListenerExample(scene.image_file, meta["source_object"], obj.dest_box, t)
                    for t in obj.instructions]
    return out


# ----------------------------------------------------------------------------------------------- train / score

def listener_loss(target_logits: Tensor, dest_logits: Tensor, target: Tensor, dest: Tensor) -> Tensor:
    """Cross-entropy of the target choice plus that of the destination choice (mean over the batch)."""
    return F.cross_entropy(target_logits, target) + F.cross_entropy(dest_logits, dest)


@stage(LISTENER)
def train_listener(examples: Sequence[ListenerExample], store: Any, vocab: Vocabulary,
                   cfg: ListenerConfig | None = None, progress: bool = False) -> tuple[Listener, list[float]]:
    """Train a fresh listener on ``examples`` (seeded by ``cfg.seed``) → (listener in eval mode, mean loss per
    epoch)."""

    cfg = cfg or ListenerConfig()
    if not examples:
        raise ValueError("train_listener: no training examples")
    previous_threads = torch.get_num_threads()
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    try:
        return _train_listener(examples, store, vocab, cfg, progress)
    finally:
        torch.set_num_threads(previous_threads)


def _train_listener(examples: Sequence[ListenerExample], store: Any, vocab: Vocabulary, cfg: ListenerConfig,
                    progress: bool) -> tuple[Listener, list[float]]:
    torch.manual_seed(cfg.seed)
    feat_dim = next(iter(store.images.values())).object_feats.shape[1]
    model = Listener(len(vocab), feat_dim, cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    losses = []
    model.train()
    for epoch in tqdm(range(cfg.epochs), desc="listener", disable=not progress):
        order = torch.randperm(len(examples), generator=gen).tolist()
        total, steps = 0.0, 0
        for start in range(0, len(order), cfg.batch_size):
            batch = collate([examples[i] for i in order[start: start + cfg.batch_size]], store, vocab)
            t_logits, d_logits = model(*listener_inputs(batch))
            loss = listener_loss(t_logits, d_logits, batch["target"], batch["dest"])
            if not torch.isfinite(loss):
                raise FloatingPointError(f"listener epoch {epoch}: loss is {float(loss)}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total, steps = total + float(loss.detach()), steps + 1
        losses.append(total / steps)
    return model.eval(), losses


@stage(LISTENER)
@torch.no_grad()
def listener_predict(listener: Listener, examples: Sequence[ListenerExample], store: Any, vocab: Vocabulary,
                     batch_size: int = 256) -> tuple[list[int], list[str]]:
    """Predicted (target index, destination code) per example."""
    listener.eval()
    targets, dests = [], []
    for start in range(0, len(examples), batch_size):
        batch = collate(examples[start: start + batch_size], store, vocab)
        t_logits, d_logits = listener(*listener_inputs(batch))
        targets += t_logits.argmax(-1).tolist()
        dests += [DEST_CODES[i] for i in d_logits.argmax(-1).tolist()]
    return targets, dests


def listener_accuracy(listener: Listener, examples: Sequence[ListenerExample], store: Any,
                      vocab: Vocabulary) -> dict[str, float]:
    """Target and destination accuracy (×100, like the other results) and both right at once."""
    if not examples:
        raise ValueError("listener_accuracy: no examples")
    targets, dests = listener_predict(listener, examples, store, vocab)
    t_ok = np.array([p == e.target for p, e in zip(targets, examples)])
    d_ok = np.array([p == e.dest for p, e in zip(dests, examples)])
    return {"n": len(examples), "target_accuracy": 100.0 * float(t_ok.mean()),
            "dest_accuracy": 100.0 * float(d_ok.mean()), "both_accuracy": 100.0 * float((t_ok & d_ok).mean())}


def chance_accuracy(examples: Sequence[ListenerExample], store: Any) -> dict[str, float]:
    """What guessing uniformly gives: mean 1/n_objects for the target, 1/4 for the destination (×100)."""
    return {"target_accuracy": 100.0 * float(np.mean([1.0 / store.images[e.image_file].object_feats.shape[0]
                                                       for e in examples])),
            "dest_accuracy": 25.0}


def vocab_hash(vocab: Vocabulary) -> str:
    return hashlib.sha256(json.dumps(vocab.itos).encode()).hexdigest()[:16]


def save_listener(path: str | Path, listener: Listener, vocab: Vocabulary, meta: dict[str, Any]) -> None:
    save_checkpoint(path, {"model": listener.state_dict(), "config": asdict(listener.cfg),
                           "vocab_size": listener.vocab_size, "feat_dim": listener.feat_dim,
                           "vocab_sha": vocab_hash(vocab), "meta": meta})


def load_listener(path: str | Path, vocab: Vocabulary) -> Listener:
    """A saved listener; refuses one trained with another vocabulary."""
    ckpt = load_checkpoint(path)
    if ckpt.get("vocab_sha") != vocab_hash(vocab):
        raise CheckpointError(f"{path}: field 'vocab_sha': trained with another vocabulary "
                              f"({ckpt.get('vocab_sha')} != {vocab_hash(vocab)})")
    model = Listener(int(ckpt["vocab_size"]), int(ckpt["feat_dim"]), ListenerConfig(**ckpt["config"]))
    model.load_state_dict(ckpt["model"])
    return model.eval()


RERANK_LISTENER_SEED = 1      # the evaluation listener uses ListenerConfig().seed (0)


def images_sha(image_files: Sequence[str]) -> str:
    return hashlib.sha256(json.dumps(sorted(set(image_files))).encode()).hexdigest()[:16]


def train_rerank_listener(data: Any, cfg: Any = None, out_path: str | Path | None = None,
                          progress: bool = False) -> tuple[Any, dict[str, Any]]:
    """The reranking listener: trained on the train split's reference instructions only, seed
    ``RERANK_LISTENER_SEED`` unless ``cfg`` says otherwise (never the evaluation listener's default seed).
    Returns (listener, meta); with ``out_path`` it is saved there with the meta."""

    cfg = cfg or ListenerConfig(seed=RERANK_LISTENER_SEED)
    if cfg.seed == ListenerConfig().seed:
        raise ValueError(f"reranking listener: seed {cfg.seed} is the evaluation listener's default seed; "
                         f"use another (default {RERANK_LISTENER_SEED})")
    examples = examples_from_scenes(data.train)
    held_out = {s.image_file for s in data.valid} | {s.image_file for s in data.test}
    leaked = sorted({e.image_file for e in examples} & held_out)
    if leaked:
        raise ValueError(f"reranking listener: {len(leaked)} train images are also valid/test images "
                         f"(e.g. {leaked[0]}); the splits overlap")
    listener, losses = train_listener(examples, data.store, data.vocab, cfg, progress=progress)
    meta = {"role": "reranking (used inside decoding, never to evaluate)", "seed": cfg.seed,
            "config": asdict(cfg), "trained_on": "train split reference instructions", "splits_seen": ["train"],
            "train_examples": len(examples), "train_images": len({e.image_file for e in examples}),
            "train_images_sha": images_sha([e.image_file for e in examples]),
            "epoch_losses": [round(v, 4) for v in losses]}
    if out_path is not None:
        Path(out_path).parent.mkdir(parents=True, exist_ok=True)
        save_listener(out_path, listener, data.vocab, meta)
    return listener, meta


def load_rerank_listener(path: str | Path, vocab: Vocabulary) -> tuple[Any, dict[str, Any]]:
    """A saved reranking listener and its meta (refused when it was trained with another vocabulary)."""

    return load_listener(path, vocab), dict(load_checkpoint(path).get("meta") or {})


def check_listeners_independent(rerank_meta: dict[str, Any], eval_report: dict[str, Any]) -> None:
    """Raise unless the reranking listener saw only the train split and has another seed than the evaluation
    listener (whose report is ``listener.load_or_train_listener``'s), which must also be train-only."""
    r_seed, e_seed = rerank_meta.get("seed"), (eval_report.get("config") or {}).get("seed")
    if r_seed is None or e_seed is None or r_seed == e_seed:
        raise ValueError(f"reranking and evaluation listeners must have different seeds (got {r_seed} and {e_seed})")
    if rerank_meta.get("splits_seen") != ["train"]:
        raise ValueError(f"reranking listener saw {rerank_meta.get('splits_seen')}, not only the train split")
    if not str(eval_report.get("trained_on", "")).startswith("train split"):
        raise ValueError(f"evaluation listener was trained on {eval_report.get('trained_on')!r}, not the train split")
