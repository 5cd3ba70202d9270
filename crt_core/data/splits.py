"""Splits as in the paper: en.train is split *by image* into train and valid (about 90/10, seeded), and the
official en.validation is the test set (Kambara & Sugiura 2021, section V-A).

A manifest records the image ids per split, the counts of images, objects and instructions, and the sha256 of
each source file. The vocabulary, built on the train split only, is saved beside it.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crt_core.config import DataConfig
from crt_core.data.loading import load_scenes
from crt_core.data.records import Sample, Scene, ref_key
from crt_core.data.vocab import Vocabulary
from crt_core.folders import claim_folder
from crt_core.paths import atomic_write_text, resolve, sha256_file

SPLIT_NAMES = ("train", "valid", "test")


def split_by_image(scenes: list[Scene], valid_fraction: float, seed: int) -> tuple[list[Scene], list[Scene]]:
    """Seeded split of scenes into (train, valid) so that no image is in both. Order within each is kept."""
    if not 0.0 < valid_fraction < 1.0:
        raise ValueError(f"valid_fraction must be in (0, 1), got {valid_fraction}")
    if len(scenes) < 2:
        raise ValueError(f"need at least 2 images to split train/valid, got {len(scenes)}")
    names = sorted(s.image_file for s in scenes)
    order = np.random.default_rng(seed).permutation(len(names))
    n_valid = min(max(1, int(round(valid_fraction * len(names)))), len(names) - 1)
    valid_names = {names[i] for i in order[:n_valid]}
    train = [s for s in scenes if s.image_file not in valid_names]
    valid = [s for s in scenes if s.image_file in valid_names]
    return train, valid


def samples_of(scenes: list[Scene]) -> list[Sample]:
    """Every (image, object, instruction) of the scenes: the unit of training."""
    return [Sample(s.image_file, oi, ii) for s in scenes for oi, o in enumerate(s.objects)
            for ii in range(len(o.instructions))]


def references_of(scenes: list[Scene]) -> dict[str, list[str]]:
    """All instructions of each (image, object), keyed by :func:`records.ref_key`: what a sentence is scored
    against."""
    return {ref_key(s.image_file, oi): list(o.instructions) for s in scenes for oi, o in enumerate(s.objects)}


def counts(scenes: list[Scene]) -> dict[str, int]:
    return {"images": len(scenes), "objects": sum(len(s.objects) for s in scenes),
            "instructions": sum(len(o.instructions) for s in scenes for o in s.objects)}


@dataclass
class Splits:
    """The three splits, their vocabulary and where they came from."""

    train: list[Scene]
    valid: list[Scene]
    test: list[Scene]
    vocab: Vocabulary
    manifest: dict
    data_dir: Path

    def scenes(self, name: str) -> list[Scene]:
        if name not in SPLIT_NAMES:
            raise ValueError(f"unknown split {name!r}; choose one of {SPLIT_NAMES}")
        return getattr(self, name)


def splits_cache_dir(data_dir: str | Path, data_cfg: DataConfig, cache_root: str | Path | None = None) -> Path:
    """Where the derived split files of ``data_dir`` go: ``CACHE/splits/<folder name>-<path hash>/seed<N>``
    (``CACHE`` = ``cache_root``, default the project's ``cache/``)."""
    data_dir = Path(data_dir).resolve()
    root = Path(cache_root) if cache_root is not None else resolve("cache")
    key = hashlib.sha256(str(data_dir).encode("utf-8")).hexdigest()[:12]
    return root / "splits" / f"{data_dir.name}-{key}" / f"seed{data_cfg.split_seed}"


def build_splits(data_dir: str | Path, data_cfg: DataConfig, out_dir: str | Path | None = None,
                 lang: str = "en") -> Splits:
    """Read en.train/en.validation, split en.train by image, build the vocabulary on train and write
    ``manifest.json`` and ``vocab.json`` into ``out_dir`` (default :func:`splits_cache_dir`: under the cache, never
    into the dataset folder, which is read-only to the tool)."""
    data_dir = Path(data_dir)
    train_all = load_scenes(data_dir, "train", lang=lang)
    test = load_scenes(data_dir, "validation", lang=lang)
    train, valid = split_by_image(train_all, data_cfg.valid_fraction, data_cfg.split_seed)
    vocab = Vocabulary.build((i for s in train for o in s.objects for i in o.instructions),
                             min_freq=data_cfg.min_freq, max_len=data_cfg.max_len)
    sources = {f"{lang}.{n}.jsonl": sha256_file(data_dir / f"{lang}.{n}.jsonl") for n in ("train", "validation")}
    parts = {"train": train, "valid": valid, "test": test}
    manifest = {
        "data_dir": str(data_dir),
        "lang": lang,
        "split_seed": data_cfg.split_seed,
        "valid_fraction": data_cfg.valid_fraction,
        "source_sha256": sources,
        "source_file": {"train": f"{lang}.train.jsonl", "valid": f"{lang}.train.jsonl",
                        "test": f"{lang}.validation.jsonl"},
        "counts": {name: counts(sc) for name, sc in parts.items()},
        "image_ids": {name: [s.image_file for s in sc] for name, sc in parts.items()},
        "vocabulary": {"size": len(vocab), "min_freq": vocab.min_freq, "max_len": vocab.max_len,
                       **{f"{name}_{k}": v for name, sc in parts.items()
                          for k, v in vocab.coverage(i for s in sc for o in s.objects for i in o.instructions).items()
                          if k in ("oov_rate", "truncated")}},
    }
    out = Path(out_dir) if out_dir is not None else splits_cache_dir(data_dir, data_cfg)
    claim_folder(out, "splits", "--out", inputs=[("DIR", data_dir)],
                 legacy=lambda f: (f / "manifest.json").is_file())     # never into the dataset or a user's folder
    # two run workers may build the same split at once (crt_core.experiments.parallel_runs): a temp file of its own each

    atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=1, sort_keys=True))
    vocab.save(out / "vocab.json")
    return Splits(train=train, valid=valid, test=test, vocab=vocab, manifest=manifest, data_dir=data_dir)
