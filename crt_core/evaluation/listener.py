"""A listener (comprehension model): given a scene and an instruction, pick the target among the annotated
objects and the destination among the four bins (DESIGN section 6, "target checks").

It answers what BLEU and CIDEr cannot: *is a generated instruction unambiguous?* The paper's stated desired
behaviour is an instruction that identifies the target among look-alikes and names the bin (Kambara & Sugiura
2021, section I). Its numbers are kept apart from the paper's metrics (their own ``listener.json`` per run and
their own table).

Model (small on purpose, d = 128 by default):

- instruction: word embeddings → bidirectional GRU → masked mean over the words → s (B, d);
- objects: x_V (the FeatureStore's pooled crop) and x_G (normalised xyxy) projected and summed, then one
  Transformer encoder layer over the scene's objects (so "the one next to the yellow bottle" can be resolved)
  → o (B, N, d); bins likewise from the four bin crops and boxes → b (B, 4, d), no relation layer;
- scores: logit_i = w·tanh(W [o_i; s; o_i ⊙ s]) for the target (masked at padding) and a separate head of the
  same form for the destination; the loss is the sum of the two cross-entropies.

Trained on the train split's reference instructions (every (image, object, instruction)), seeded, Adam. Its
accuracy on the test references is its **ceiling**: a generated sentence cannot be expected to do better.

Files: ``results/listener/<profile>/listener.pt`` (weights, config, the vocabulary's tokens) and
``report.json`` (accuracies; seeds; what it was trained on).
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..data.records import DEST_CODES, Scene
from ..data.vocab import PAD_ID, Vocabulary


@dataclass
class ListenerConfig:
    d_model: int = 128
    n_heads: int = 4
    d_ff: int = 256
    dropout: float = 0.1
    epochs: int = 10
    batch_size: int = 64
    lr: float = 1e-3
    seed: int = 0
    num_threads: int | None = 1   # torch threads while training; 1 is ~10x faster than 2 on a busy 2-core CPU


@dataclass(frozen=True)
class ListenerExample:
    """One instruction about one (image, object): the listener must recover ``target`` and ``dest``."""

    image_file: str
    target: int          # object index in the scene
    dest: str            # "tl" | "tr" | "bl" | "br"
    sentence: str


# ----------------------------------------------------------------------------------------------- the model

class PairScorer(nn.Module):
    """logit = w·tanh(W [x; s; x ⊙ s]) for every candidate x given the sentence vector s."""

    def __init__(self, d: int) -> None:
        super().__init__()
        self.hidden = nn.Linear(3 * d, d)
        self.out = nn.Linear(d, 1)

    def forward(self, cand: Tensor, s: Tensor) -> Tensor:
        s = s[:, None].expand_as(cand)                                   # (B, N, d)
        return self.out(torch.tanh(self.hidden(torch.cat([cand, s, cand * s], dim=-1))))[..., 0]  # (B, N)


class Listener(nn.Module):
    def __init__(self, vocab_size: int, feat_dim: int, cfg: ListenerConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.cfg, self.vocab_size, self.feat_dim = cfg, vocab_size, feat_dim
        self.embed = nn.Embedding(vocab_size, d, padding_idx=PAD_ID)
        self.gru = nn.GRU(d, d // 2, batch_first=True, bidirectional=True)
        self.obj_visual = nn.Linear(feat_dim, d)
        self.obj_geo = nn.Sequential(nn.Linear(4, d), nn.ReLU(), nn.Linear(d, d))
        self.bin_visual = nn.Linear(feat_dim, d)
        self.bin_geo = nn.Sequential(nn.Linear(4, d), nn.ReLU(), nn.Linear(d, d))
        self.relate = nn.TransformerEncoderLayer(d, cfg.n_heads, cfg.d_ff, cfg.dropout, batch_first=True)
        self.drop = nn.Dropout(cfg.dropout)
        self.target_head = PairScorer(d)
        self.dest_head = PairScorer(d)

    def encode_sentence(self, tokens: Tensor) -> Tensor:
        """tokens (B, L) → s (B, d): masked mean of the BiGRU states."""
        mask = (tokens != PAD_ID).float()                                # (B, L)
        h, _ = self.gru(self.drop(self.embed(tokens)))                   # (B, L, d)
        return (h * mask[..., None]).sum(1) / mask.sum(1, keepdim=True).clamp(min=1.0)

    def forward(self, tokens: Tensor, obj_feats: Tensor, obj_boxes: Tensor, obj_mask: Tensor, bin_feats: Tensor,
                bin_boxes: Tensor) -> tuple[Tensor, Tensor]:
        """tokens (B, L), obj_feats (B, N, D), obj_boxes (B, N, 4), obj_mask (B, N) bool (True = real),
        bin_feats (B, 4, D), bin_boxes (B, 4, 4) → target logits (B, N) (-inf at padding), dest logits (B, 4)."""
        s = self.encode_sentence(tokens)                                 # (B, d)
        o = self.obj_visual(obj_feats) + self.obj_geo(obj_boxes)         # (B, N, d)
        o = self.relate(o, src_key_padding_mask=~obj_mask)               # (B, N, d)
        b = self.bin_visual(bin_feats) + self.bin_geo(bin_boxes)         # (B, 4, d)
        target = self.target_head(o, s).masked_fill(~obj_mask, float("-inf"))
        return target, self.dest_head(b, s)


# ----------------------------------------------------------------------------------------------- data

def examples_from_scenes(scenes: Sequence[Scene]) -> list[ListenerExample]:
    """Every reference instruction of the scenes, with its object and annotated destination."""
    return [ListenerExample(s.image_file, i, o.dest_box, text) for s in scenes for i, o in enumerate(s.objects)
            for text in o.instructions]


def examples_from_predictions(path: str | Path) -> list[ListenerExample]:
    """A run's ``predictions.jsonl`` (``{"key": "<image>#<object>", "dest_box", "prediction"}`` per line), read
    and checked by :func:`crt_core.experiments.load_predictions`."""
    from ..experiments import load_predictions

    out = []
    for key, row in load_predictions(path, required=("dest_box", "prediction")).items():
        image_file, obj = key.rsplit("#", 1)
        out.append(ListenerExample(image_file, int(obj), row["dest_box"], row["prediction"]))
    return out


def examples_from_augmented(data_dir: str | Path, images: set[str] | None = None,
                            split: str = "train") -> list[ListenerExample]:
    """The generated instructions of a ``crt augment`` folder, mapped back to the source object
    (``generated.source_object``); only ``images`` when given (e.g. the train split, never valid/test)."""
    from ..data.loading import load_scenes

    import warnings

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


def collate(examples: Sequence[ListenerExample], store: Any, vocab: Vocabulary) -> dict[str, Tensor]:
    """Examples → padded tensors: tokens (B, L), obj_feats (B, N, D), obj_boxes (B, N, 4), obj_mask (B, N),
    bin_feats (B, 4, D), bin_boxes (B, 4, 4), target (B,), dest (B,)."""
    from ..training import encode_instructions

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


# ----------------------------------------------------------------------------------------------- train / score

def listener_loss(target_logits: Tensor, dest_logits: Tensor, target: Tensor, dest: Tensor) -> Tensor:
    """Cross-entropy of the target choice plus that of the destination choice (mean over the batch)."""
    return F.cross_entropy(target_logits, target) + F.cross_entropy(dest_logits, dest)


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
    from tqdm.auto import tqdm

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
    from ..checkpoint import save_checkpoint

    save_checkpoint(path, {"model": listener.state_dict(), "config": asdict(listener.cfg),
                           "vocab_size": listener.vocab_size, "feat_dim": listener.feat_dim,
                           "vocab_sha": vocab_hash(vocab), "meta": meta})


def load_listener(path: str | Path, vocab: Vocabulary) -> Listener:
    """A saved listener; refuses one trained with another vocabulary."""
    from ..checkpoint import CheckpointError, load_checkpoint

    ckpt = load_checkpoint(path)
    if ckpt.get("vocab_sha") != vocab_hash(vocab):
        raise CheckpointError(f"{path}: field 'vocab_sha': trained with another vocabulary "
                              f"({ckpt.get('vocab_sha')} != {vocab_hash(vocab)})")
    model = Listener(int(ckpt["vocab_size"]), int(ckpt["feat_dim"]), ListenerConfig(**ckpt["config"]))
    model.load_state_dict(ckpt["model"])
    return model.eval()


def listener_dir(profile_name: str, root: str | Path = "results/listener") -> Path:
    from ..paths import resolve

    return resolve(root) / profile_name


def load_or_train_listener(profile: Any, data: Any = None, cfg: ListenerConfig | None = None,
                           out_dir: str | Path | None = None, progress: bool = False
                           ) -> tuple[Listener, dict[str, Any]]:
    """The profile's listener: loaded from ``out_dir`` (default ``results/listener/<profile>``) when it was
    trained with this config and vocabulary, else trained on the train split and saved with a report of its
    accuracy on the valid and test references (the ceiling) and chance."""
    from ..checkpoint import CheckpointError, atomic_write_text
    from ..training import prepare_run_data

    cfg = cfg or ListenerConfig()
    data = data if data is not None else prepare_run_data(profile)
    out = Path(out_dir) if out_dir is not None else listener_dir(profile.name)
    ckpt_path, report_path = out / "listener.pt", out / "report.json"
    if ckpt_path.is_file() and report_path.is_file():
        report = json.loads(report_path.read_text(encoding="utf-8"))
        if report.get("config") == asdict(cfg) and report.get("vocab_sha") == vocab_hash(data.vocab):
            try:
                return load_listener(ckpt_path, data.vocab), report
            except CheckpointError:
                pass
    t0 = time.perf_counter()
    train_ex = examples_from_scenes(data.train)
    listener, losses = train_listener(train_ex, data.store, data.vocab, cfg, progress=progress)
    test_ex = examples_from_scenes(data.test)
    report = {"profile": profile.name, "config": asdict(cfg), "vocab_sha": vocab_hash(data.vocab),
              "trained_on": "train split reference instructions", "train_examples": len(train_ex),
              "train_seconds": round(time.perf_counter() - t0, 2), "epoch_losses": [round(v, 4) for v in losses],
              "train": listener_accuracy(listener, train_ex, data.store, data.vocab),
              "valid": listener_accuracy(listener, examples_from_scenes(data.valid), data.store, data.vocab),
              "test_references": listener_accuracy(listener, test_ex, data.store, data.vocab),
              "chance_test": chance_accuracy(test_ex, data.store),
              "note": "test_references is the ceiling for scoring generated sentences"}
    out.mkdir(parents=True, exist_ok=True)
    save_listener(ckpt_path, listener, data.vocab, {"report": "report.json"})
    atomic_write_text(report_path, json.dumps(report, indent=1, sort_keys=True))
    return listener, report


def score_run_with_listener(run_dir: str | Path, listener: Listener, data: Any) -> dict[str, Any]:
    """Listener accuracy on one run's generated test sentences (``predictions.jsonl``): is each sentence
    specific enough to pick its target and its bin? ×100."""
    run_dir = Path(run_dir)
    path = run_dir / "predictions.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found (the run has not been evaluated)")
    from .object_scores import predictions_sha256

    result = listener_accuracy(listener, examples_from_predictions(path), data.store, data.vocab)
    return {"run_id": run_dir.name, "predictions_sha256": predictions_sha256(path),     # a later change is seen
            **{f"listener_{k}" if k != "n" else k: v for k, v in result.items()}}


def listener_table(results_dir: str | Path, profile: Any, data: Any = None, listener: Listener | None = None,
                   cfg: ListenerConfig | None = None) -> Any:
    """Listener accuracies per method and condition (mean ± std over seeds, ddof 1), kept apart from the
    paper's metrics, with the listener's test-reference ceiling and chance as extra rows. Each run's numbers
    are also written to ``RUN/listener.json``."""
    import pandas as pd

    from ..checkpoint import atomic_write_text
    from ..config import get_profile
    from ..experiments import aggregate, load_results
    from ..training import prepare_run_data

    from ..paths import resolve

    profile = get_profile(profile) if isinstance(profile, str) else profile
    results_dir = resolve(results_dir)
    runs = load_results(results_dir, profile.name)
    if runs.empty:
        return pd.DataFrame()
    data = data if data is not None else prepare_run_data(profile)
    report: dict[str, Any] = {}
    if listener is None:
        listener, report = load_or_train_listener(profile, data, cfg)
    rows = []
    for _, run in runs.iterrows():
        scored = score_run_with_listener(results_dir / run["run_id"], listener, data)
        atomic_write_text(results_dir / run["run_id"] / "listener.json", json.dumps(scored, indent=1))
        rows.append({"method": run["method"], "condition": run["condition"], "seed": run["seed"], **scored})
    metrics = ("listener_target_accuracy", "listener_dest_accuracy", "listener_both_accuracy")
    table = aggregate(pd.DataFrame(rows), metrics)
    keep = ["method", "condition", "n"] + [f"{m} {s}" for m in metrics for s in ("mean", "std")]
    table = table[keep]
    extra = []
    if "test_references" in report:
        ref = report["test_references"]
        extra.append({"method": "reference (ceiling)", "condition": "-", "n": 1,
                      **{f"listener_{k}_accuracy mean": ref[f"{k}_accuracy"] for k in ("target", "dest", "both")}})
        ch = report["chance_test"]
        extra.append({"method": "chance", "condition": "-", "n": 1,
                      "listener_target_accuracy mean": ch["target_accuracy"],
                      "listener_dest_accuracy mean": ch["dest_accuracy"]})
    return pd.concat([table, pd.DataFrame(extra)], ignore_index=True) if extra else table
