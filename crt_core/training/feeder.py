"""What a run reads: its data (splits, vocabulary, cached features) and the seeded, shardable batches of it.

- :func:`prepare_run_data`: splits, vocabulary and feature store of a profile's data (built on first use).
- :class:`TrainingData`: each epoch a seeded permutation of the train samples, cut into batches of
  (FeatureBatch, tokens_in, tokens_out); its state (generator, epoch, order, position) resumes bit-identically.
  Under DDP every rank draws the same order and takes its interleaved share of each global batch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Protocol, Sequence

import torch
from torch import Tensor

from crt_core.config import Profile, TrainConfig
from crt_core.data.prepare import ensure_dataset
from crt_core.data.records import Sample, Scene
from crt_core.data.splits import build_splits, splits_cache_dir
from crt_core.data.vocab import Vocabulary, encode_instructions
from crt_core.features import load_or_build_features
from crt_core.models.base import FeatureBatch
from crt_core.paths import resolve
from crt_core.tokens import PAD_ID
from crt_core.training.checkpoint import CheckpointError


class FeatureSource(Protocol):
    """Anything that turns samples into model inputs (``crt_core.features.FeatureStore``, or a fake in tests)."""

    def batch(self, samples: Sequence[Sample]) -> FeatureBatch: ...


@dataclass
class RunData:
    """What a run trains, validates and tests on: a feature source, the vocabulary and the three splits."""

    store: FeatureSource
    vocab: Vocabulary
    train: list[Scene]
    valid: list[Scene]
    test: list[Scene]
    provenance: dict[str, Any] = field(default_factory=dict)

    def scenes(self, split: str) -> list[Scene]:
        if split not in ("train", "valid", "test"):
            raise ValueError(f"unknown split {split!r}; choose one of ('train', 'valid', 'test')")
        return getattr(self, split)


def run_splits(profile: Profile, data_dir: str | Path | None = None) -> tuple[Path, Any]:
    """(data folder, splits) of ``profile.data``: the train/valid/test scenes and the vocabulary, no features
    (the synthetic data is generated on first use; splits/ go beside the feature cache, not into the data)."""
    if data_dir is None:
        root = ensure_dataset(profile.data)
    else:
        root = resolve(data_dir)
    cache_root = resolve(profile.features.cache_dir).parent
    return root, build_splits(root, profile.data, out_dir=splits_cache_dir(root, profile.data, cache_root))


def prepare_run_data(profile: Profile, data_dir: str | Path | None = None, device: str = "cpu",
                     progress: bool = True) -> RunData:
    """Splits, vocabulary and cached features of ``profile.data`` (built on first use; ``progress`` shows the
    feature extraction's bar)."""
    root, splits = run_splits(profile, data_dir)
    scenes = splits.train + splits.valid + splits.test
    store = load_or_build_features(scenes, root, profile.features, profile.data, device=device, progress=progress)
    provenance = {"data_dir": str(root), "manifest_counts": splits.manifest.get("counts"),
                  "source_sha256": splits.manifest.get("source_sha256"),
                  "features": dict(getattr(store, "provenance", {}) or {})}
    return RunData(store=store, vocab=splits.vocab, train=splits.train, valid=splits.valid, test=splits.test,
                   provenance=provenance)


GRID_METHODS = ("sat", "aben")   # the methods that read the whole-image grid (CRT/ORT read regions only)


def store_batch(store: FeatureSource, samples: Sequence[Sample], with_grid: bool | None = None) -> FeatureBatch:
    """``store.batch(samples)``, without stacking the grid when ``with_grid`` is False and the store can skip it
    (a 14x14x1280 grid per sample is most of a batch's bytes, and CRT/ORT never read it)."""
    if with_grid is False and getattr(store, "has_grid", False):
        return store.batch(samples, with_grid=False)
    return store.batch(samples)


def instructions_of(scenes: Sequence[Scene], samples: Sequence[Sample]) -> list[str]:
    """The instruction text of each sample; a sample that points outside its scene raises, naming it."""
    by_image = {s.image_file: s for s in scenes}
    texts = []
    for sample in samples:
        scene = by_image.get(sample.image_file)
        if scene is None:
            raise KeyError(f"sample {sample}: image_file {sample.image_file!r} is not in the scenes")
        try:
            texts.append(scene.objects[sample.object_index].instructions[sample.instruction_index])
        except IndexError:
            where = f"{scene.source}: line {scene.line}: " if scene.source else ""
            raise KeyError(f"{where}sample {sample}: object_index/instruction_index out of range") from None
    return texts


class TrainingData:
    """Seeded, shardable batches of (FeatureBatch, tokens_in (B, T), tokens_out (B, T)).

    ``tokens`` (N, L) are the full ``BOS .. EOS PAD..`` sequences of ``samples``; a batch is cut to its longest
    sequence, ``tokens_in = seq[:, :-1]`` and ``tokens_out = seq[:, 1:]`` (teacher forcing, PAD-padded).

    Order: each epoch draws ``torch.randperm(N, generator=self.generator)``; the generator is seeded once with
    ``seed`` and its state, the epoch, the current order and the position within it are :meth:`state_dict`, so a
    resumed run continues with exactly the batches it would have seen.
    """

    def __init__(self, store: FeatureSource, samples: Sequence[Sample], tokens: Tensor, batch_size: int,
                 seed: int, rank: int = 0, world_size: int = 1) -> None:
        if tokens.dim() != 2 or tokens.shape[0] != len(samples) or tokens.shape[1] < 2:
            raise ValueError(f"tokens must be (N={len(samples)}, L>=2), got {tuple(tokens.shape)}")
        if len(samples) == 0:
            raise ValueError("TrainingData: no training samples")
        if batch_size < 1:
            raise ValueError(f"train.batch_size must be >= 1, got {batch_size}")
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} outside world size {world_size}")
        self.store = store
        self.samples = list(samples)
        self.tokens = tokens.long()
        self.batch_size = batch_size
        self.rank, self.world_size = rank, world_size
        self.generator = torch.Generator().manual_seed(seed)
        self.epoch = 0
        self.position = 0              # global samples of ``order`` consumed in this epoch
        self.order: Tensor | None = None
        self.with_grid: bool | None = None   # False: batches without the grid (set by the loop for CRT/ORT)

    @classmethod
    def from_scenes(cls, store: FeatureSource, vocab: Vocabulary, scenes: Sequence[Scene],
                    samples: Sequence[Sample], batch_size: int, seed: int, rank: int = 0,
                    world_size: int = 1) -> "TrainingData":
        tokens = encode_instructions(vocab, instructions_of(scenes, samples))
        return cls(store, samples, tokens, batch_size, seed, rank, world_size)

    @property
    def global_batch(self) -> int:
        return self.batch_size * self.world_size

    def padded_size(self) -> int:
        """N rounded up to a multiple of the world size (the order wraps around to fill it)."""
        return math.ceil(len(self.samples) / self.world_size) * self.world_size

    def steps_per_epoch(self) -> int:
        return math.ceil(self.padded_size() / self.global_batch)

    def start_epoch(self) -> None:
        perm = torch.randperm(len(self.samples), generator=self.generator)         # (N,)
        extra = self.padded_size() - len(perm)
        self.order = torch.cat([perm, perm[:extra]]) if extra else perm
        self.position = 0

    def epoch_done(self) -> bool:
        return self.order is not None and self.position >= len(self.order)

    def end_epoch(self) -> None:
        self.epoch += 1
        self.order = None
        self.position = 0

    def next_batch(self) -> tuple[FeatureBatch, Tensor, Tensor, int]:
        """This rank's share of the next global batch → (features, tokens_in, tokens_out, global samples)."""
        if self.order is None or self.epoch_done():
            raise RuntimeError("next_batch: call start_epoch() first (epoch finished or not started)")
        chunk = self.order[self.position: self.position + self.global_batch]       # (≤ B·W,)
        self.position += len(chunk)
        mine = chunk[self.rank:: self.world_size]                                  # (≤ B,)
        seq = self.tokens.index_select(0, mine)                                    # (B, L)
        length = int((seq != PAD_ID).sum(dim=1).max())
        seq = seq[:, :length]
        feats = store_batch(self.store, [self.samples[int(i)] for i in mine], self.with_grid)
        if feats.batch_size != len(mine):
            raise ValueError(f"feature store returned {feats.batch_size} rows for {len(mine)} samples")
        return feats, seq[:, :-1], seq[:, 1:], len(chunk)

    def progress(self) -> float:
        """Epochs done, fractional: 1.5 = half-way through the second epoch."""
        if self.order is None:
            return float(self.epoch)
        return self.epoch + self.position / len(self.order)

    def state_dict(self) -> dict[str, Any]:
        return {"generator": self.generator.get_state(), "epoch": self.epoch, "position": self.position,
                "order": None if self.order is None else self.order.clone(), "num_samples": len(self.samples),
                "batch_size": self.batch_size, "world_size": self.world_size}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        for key, mine in (("num_samples", len(self.samples)), ("batch_size", self.batch_size),
                          ("world_size", self.world_size)):
            if state[key] != mine:
                raise CheckpointError(f"data state: field {key!r} is {state[key]} in the checkpoint, {mine} now")
        self.generator.set_state(state["generator"])
        self.epoch, self.position = int(state["epoch"]), int(state["position"])
        self.order = None if state["order"] is None else state["order"].clone()


def subset_samples(samples: Sequence[Sample], max_samples: int | None, seed: int) -> list[Sample]:
    """A seeded subset of at most ``max_samples`` samples, in their original order (all when None)."""
    if max_samples is None or max_samples >= len(samples):
        return list(samples)
    if max_samples < 1:
        raise ValueError(f"train.aben_max_samples must be >= 1 or null, got {max_samples}")
    pick = torch.randperm(len(samples), generator=torch.Generator().manual_seed(seed))[:max_samples]
    return [samples[int(i)] for i in pick.sort().values]


def max_train_samples(train_cfg: TrainConfig, method: str) -> int | None:
    """The per-method sample cap of the config: ``aben_max_samples`` applies to ABEN only (paper: 4,000)."""
    return train_cfg.aben_max_samples if method == "aben" else None


def epochs_for(train_cfg: TrainConfig, method: str) -> int:
    if method not in train_cfg.epochs:
        raise ValueError(f"train.epochs has no entry for method {method!r} (has {sorted(train_cfg.epochs)})")
    epochs = int(train_cfg.epochs[method])
    if epochs < 1:
        raise ValueError(f"train.epochs[{method!r}] must be >= 1, got {epochs}")
    return epochs
