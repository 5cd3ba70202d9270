"""How hard is a dataset? Three reference points on its test split, beside the paper's ORT and CRT rows.

- **constant sentence**: one training sentence said for every test object, the one with the best CIDEr-D on
  the *train* split among a bounded candidate set (:data:`CONSTANT_CANDIDATES` most frequent training sentences
  plus as many others drawn with a fixed seed). Doing nothing should not beat a trained blind model of the paper
  (ORT: BLEU-4 8.0, ROUGE-L 39.4), or the metrics of the dataset say little.
- **nearest-neighbour copy**: for each test object, the first instruction of the training object whose target
  crop feature (the project's backbone and feature cache, exactly as ``crt train`` builds them) is closest by
  cosine. It sees the target's appearance but neither the destination nor the scene.
- **human leave-one-out**: every test reference scored against the same object's other references (objects
  with a single reference are left out): how far the annotators agree with one another. It is **not a ceiling**
  for the methods, which are scored otherwise: one sentence per object against *all* n of its references, where
  this row scores each of the n references against the other n − 1 (fewer references lower BLEU-4 and CIDEr-D),
  and a model's one consensus wording can match every annotator better than any single annotator does (models
  outscore humans on CIDEr-D in image captioning too). Scoring the models on the same n − 1 references would fix
  the first difference, not the second, so the row is named for what it measures instead.

All rows are scored by :func:`crt_core.evaluation.metrics.score`'s pipeline (one :class:`~crt_core.evaluation.metrics.Scorer`, one
METEOR start): BLEU-4, ROUGE-L, METEOR and CIDEr-D on the paper's x100 scale.

The train-side choice of the constant uses :func:`constant_cider_d`, an exact CIDEr-D of a constant candidate
against many objects at once (inverted n-gram index, numpy), which the tests pin to pycocoevalcap's ``Cider``.
"""
from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crt_core.data.records import Scene, ref_key
from crt_core.data.splits import build_splits
from crt_core.data.vocab import tokenize
from crt_core.evaluation.metrics import Scorer
from crt_core.paths import atomic_write_text, display_paths, resolve
from crt_core.training import prepare_run_data

CONSTANT_CANDIDATES = 150       # most frequent training sentences tried as the constant (+ as many random ones)
CALIBRATION_METRICS = ("BLEU4", "ROUGE-L", "METEOR", "CIDEr-D")
CIDER_SIGMA = 6.0
LOO_MEANING = ("human leave-one-out: each test reference scored against its object's other n − 1 references, i.e. "
               "how far the annotators agree with one another; not a ceiling for the methods, which are scored with "
               "one sentence per object against all n references (more references raise BLEU-4 and CIDEr-D), and "
               "one consensus wording can match every annotator better than any single annotator does")


# ----------------------------------------------------------------------------------------------- CIDEr-D, fast
def _ngrams(tokens: list[str], n: int) -> Counter:
    return Counter(tuple(tokens[i:i + n]) for i in range(len(tokens) - n + 1))


class ConstantCider:
    """CIDEr-D (pycocoevalcap's ``Cider``, sigma 6, corpus document frequencies) of one candidate sentence said
    for *every* object of ``references`` ({id: [sentence, ...]}), for many candidates cheaply.

    Per n = 1..4 it stores, for every n-gram, the (reference index, tf-idf value) pairs; a candidate touches only
    the references that share its n-grams."""

    def __init__(self, references: dict[str, list[str]]):
        self.ids = list(references)
        refs = [[tokenize(r) for r in references[k]] for k in self.ids]
        n_docs = len(refs)
        self.log_n = math.log(float(n_docs))
        self.df: Counter = Counter()
        for rs in refs:
            self.df.update({g for r in rs for n in range(1, 5) for g in _ngrams(r, n)})
        self.owner = np.array([d for d, rs in enumerate(refs) for _ in rs], dtype=np.int64)   # ref -> object
        self.per_object = np.array([len(rs) for rs in refs], dtype=np.float64)
        flat = [r for rs in refs for r in rs]
        self.ref_len = np.array([len(r) for r in flat], dtype=np.float64)
        self.index: list[dict[tuple, tuple[np.ndarray, np.ndarray]]] = []
        self.norm = np.zeros((4, len(flat)))
        for n in range(1, 5):
            postings: dict[tuple, tuple[list[int], list[float]]] = {}
            for j, r in enumerate(flat):
                for g, tf in _ngrams(r, n).items():
                    v = tf * self._idf(g)
                    self.norm[n - 1, j] += v * v
                    p = postings.setdefault(g, ([], []))
                    p[0].append(j)
                    p[1].append(v)
            self.index.append({g: (np.array(a, dtype=np.int64), np.array(b)) for g, (a, b) in postings.items()})
        self.norm = np.sqrt(self.norm)

    def _idf(self, g: tuple) -> float:
        return self.log_n - math.log(max(1.0, float(self.df.get(g, 0))))

    def per_object_scores(self, sentence: str) -> np.ndarray:
        """(n_objects,) CIDEr-D x10 raw scale (pycocoevalcap's per-image values) of ``sentence`` everywhere."""
        toks = tokenize(sentence)
        sims = np.zeros(len(self.ref_len))
        for n in range(1, 5):
            acc = np.zeros(len(self.ref_len))
            hyp = {g: tf * self._idf(g) for g, tf in _ngrams(toks, n).items()}
            h_norm = math.sqrt(sum(v * v for v in hyp.values()))
            for g, hv in hyp.items():
                if g in self.index[n - 1]:
                    idx, rv = self.index[n - 1][g]
                    acc[idx] += np.minimum(hv, rv) * rv
            denom = h_norm * self.norm[n - 1]
            sims += np.divide(acc, denom, out=np.zeros_like(acc), where=denom != 0)
        delta = len(toks) - self.ref_len
        sims *= np.exp(-(delta ** 2) / (2 * CIDER_SIGMA ** 2)) / 4.0      # mean over n, length penalty
        per_obj = np.bincount(self.owner, weights=sims, minlength=len(self.ids)) / self.per_object
        return per_obj * 10.0

    def score(self, sentence: str) -> float:
        """Corpus CIDEr-D x100 (the paper's scale)."""
        return float(self.per_object_scores(sentence).mean() * 100.0)


def constant_cider_d(sentence: str, references: dict[str, list[str]]) -> float:
    """CIDEr-D x100 of ``sentence`` said for every id of ``references``."""
    return ConstantCider(references).score(sentence)


# ----------------------------------------------------------------------------------------------- the rows
def references_of(scenes: Sequence[Scene]) -> dict[str, list[str]]:
    return {ref_key(s.image_file, i): list(o.instructions) for s in scenes for i, o in enumerate(s.objects)
            if o.instructions}


def candidate_sentences(train: Sequence[Scene], k: int = CONSTANT_CANDIDATES, seed: int = 0) -> list[str]:
    """The ``k`` most frequent training sentences (by their token string) plus ``k`` others drawn with ``seed``."""
    by_tokens: dict[str, str] = {}
    counts: Counter = Counter()
    for s in train:
        for o in s.objects:
            for t in o.instructions:
                key = " ".join(tokenize(t))
                if key:
                    by_tokens.setdefault(key, t)
                    counts[key] += 1
    ranked = [key for key, _ in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))]
    top, rest = ranked[:k], ranked[k:]
    rng = np.random.default_rng(seed)
    extra = [rest[i] for i in sorted(rng.choice(len(rest), size=min(k, len(rest)), replace=False))] if rest else []
    return [by_tokens[key] for key in top + extra]


def best_constant(train: Sequence[Scene], k: int = CONSTANT_CANDIDATES, seed: int = 0) -> tuple[str, float]:
    """(sentence, train CIDEr-D x100) of the best constant among :func:`candidate_sentences`."""
    refs = references_of(train)
    if not refs:
        raise ValueError("best_constant: the train split has no instructions")
    cider = ConstantCider(refs)
    scored = [(cider.score(c), c) for c in candidate_sentences(train, k, seed)]
    value, sentence = max(scored, key=lambda vc: (vc[0], -len(vc[1])))
    return sentence, value


def nearest_neighbour_copies(train: Sequence[Scene], test: Sequence[Scene], store: Any) -> dict[str, str]:
    """{test id: the first instruction of the training object with the closest target crop feature (cosine)}.

    ``store`` is a :class:`crt_core.features.FeatureStore` (or anything with ``images[name].object_feats``)
    holding both splits."""
    keys, texts, feats = [], [], []
    for s in train:
        f = store.images[s.image_file].object_feats
        for i, o in enumerate(s.objects):
            if o.instructions:
                texts.append(o.instructions[0])
                feats.append(f[i])
    if not feats:
        raise ValueError("nearest_neighbour_copies: the train split has no instructions")
    bank = np.stack([np.asarray(x, dtype=np.float32) for x in feats])           # (M, D)
    bank /= np.linalg.norm(bank, axis=1, keepdims=True) + 1e-8
    out: dict[str, str] = {}
    for s in test:
        f = np.asarray(store.images[s.image_file].object_feats, dtype=np.float32)   # (n_obj, D)
        f = f / (np.linalg.norm(f, axis=1, keepdims=True) + 1e-8)
        best = (f @ bank.T).argmax(axis=1)
        for i, o in enumerate(s.objects):
            if o.instructions:
                keys.append(ref_key(s.image_file, i))
                out[keys[-1]] = texts[int(best[i])]
    return out


def leave_one_out(test: Sequence[Scene]) -> tuple[dict[str, str], dict[str, list[str]]]:
    """Candidates and references of the human leave-one-out row: each reference against its object's other ones
    (keys "<image>#<object>~<j>")."""
    cands: dict[str, str] = {}
    refs: dict[str, list[str]] = {}
    for s in test:
        for i, o in enumerate(s.objects):
            if len(o.instructions) < 2:
                continue
            for j, t in enumerate(o.instructions):
                k = f"{ref_key(s.image_file, i)}~{j}"
                cands[k] = t
                refs[k] = [r for m, r in enumerate(o.instructions) if m != j]
    return cands, refs


@dataclass
class Calibration:
    rows: dict[str, dict[str, float]]       # row name -> metric -> value (x100)
    constant: str                           # the chosen constant sentence
    constant_train_cider: float
    details: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        return {"rows": self.rows, "constant_sentence": self.constant,
                "constant_train_cider_d": round(self.constant_train_cider, 3), "details": self.details}


def calibrate(train: Sequence[Scene], test: Sequence[Scene], store: Any | None = None,
              scorer: Any | None = None, k: int = CONSTANT_CANDIDATES) -> Calibration:
    """The three rows on ``test`` (the constant chosen on ``train``). Without a feature ``store`` the
    nearest-neighbour row is left out (and the reason recorded)."""
    constant, train_cider = best_constant(train, k)
    test_refs = references_of(test)
    if not test_refs:
        raise ValueError("calibrate: the test split has no instructions")
    runs: dict[str, tuple[dict[str, str], dict[str, list[str]]]] = {
        "constant sentence": ({key: constant for key in test_refs}, test_refs)}
    details: dict[str, Any] = {"candidates": len(candidate_sentences(train, k)), "test_objects": len(test_refs)}
    if store is not None:
        runs["nearest-neighbour copy"] = (nearest_neighbour_copies(train, test, store), test_refs)
        details["features"] = {k2: v for k2, v in (getattr(store, "provenance", {}) or {}).items()
                               if k2 in ("backbone", "feat_dim", "weights", "crop_size", "cache_hit")}
    else:
        details["nearest-neighbour copy"] = "left out: no feature store given"
    loo_c, loo_r = leave_one_out(test)
    if loo_c:
        runs["human leave-one-out"] = (loo_c, loo_r)
    details["loo_references"] = len(loo_c)
    own = scorer is None
    scorer = Scorer(spice="off") if own else scorer
    rows: dict[str, dict[str, float]] = {}
    try:
        for name, (c, r) in runs.items():
            res = scorer.score(c, r, metrics=CALIBRATION_METRICS)
            rows[name] = {m: round(float(res[m]), 2) for m in CALIBRATION_METRICS}
    finally:
        if own:
            scorer.close()
    return Calibration(rows=rows, constant=constant, constant_train_cider=train_cider, details=details)


CALIBRATION_DIR = "results/calibration"


def save_calibration(cal: Calibration, profile_name: str, out_dir: str | Path = CALIBRATION_DIR) -> Path:
    """``out_dir/<profile>.json`` (:meth:`Calibration.to_json`), which Table II's calibration rows read."""

    path = resolve(out_dir) / f"{profile_name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    record = display_paths({"profile": profile_name, **cal.to_json()})     # no machine paths (weights file)
    atomic_write_text(path, json.dumps(record, indent=1, sort_keys=True))
    return path


def calibrate_dataset(data_dir: str | Path, profile: Any, with_features: bool = True,
                      device: str = "cpu", out_dir: str | Path | None = CALIBRATION_DIR) -> Calibration:
    """:func:`calibrate` on a PFN-PIC-format folder: the profile's train/test split (``build_splits``) and, for
    the nearest-neighbour row, the feature cache ``crt train`` uses (``prepare_run_data``; built on first use).
    The result is saved as ``out_dir/<profile>.json`` (:func:`save_calibration`; ``out_dir=None``: not saved)."""
    if with_features:
        data = prepare_run_data(profile, data_dir=data_dir, device=device, progress=False)   # no widget bar
        cal = calibrate(data.train, data.test, store=data.store)
    else:
        splits = build_splits(data_dir, profile.data)
        cal = calibrate(splits.train, splits.test, store=None)
    if out_dir is not None:
        save_calibration(cal, profile.name, out_dir)
    return cal
