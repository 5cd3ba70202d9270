"""Per-object scores of one run, kept so that corpus metrics can be recomputed on any resample of test images.

The claims table (:mod:`.claims`) bootstraps over test images, so it needs, per (image, object) of a run:

- **BLEU-4**: not a mean of sentence scores. pycocoevalcap's corpus BLEU (``Bleu(4)``, option "closest") sums,
  over the scored sentences, the candidate length, the closest reference length (ties to the shorter), and per
  n = 1..4 the number of candidate n-grams ("guess") and of those clipped by the references' maximum counts
  ("correct"); BLEU-4 = (Π_n (correct_n + 1e-15) / (guess_n + 1e-9))^(1/4), times the brevity penalty
  exp(1 − r/c) when c < r. :func:`bleu_statistics` keeps these 10 numbers per object and :func:`corpus_bleu4`
  turns any sum of them into the exact corpus value (``tests/test_object_scores.py`` pins it to pycocoevalcap).
- **CIDEr-D and ROUGE-L**: their corpus values *are* the means of pycocoevalcap's per-object scores (CIDEr-D's
  document frequencies are those of the whole test split and are kept fixed under resampling).
- **METEOR**: its corpus score is computed by the jar from pooled statistics, not as a mean; here it is
  *approximated* by the mean of its per-sentence scores (the claims table says so).

All on the paper's ×100 scale, in the object unit (one sentence per (image, object) against all its references).
:func:`run_object_scores` caches them in ``RUN/object_scores.json`` with the SHA-256 of ``predictions.jsonl``;
a changed predictions file makes the cache stale and it is recomputed.
"""
from __future__ import annotations

import hashlib
import json
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from crt_core.evaluation.metrics import Scorer
from crt_core.evaluation.predictions import load_predictions
from crt_core.paths import atomic_write_text

OBJECT_SCORES_FILE = "object_scores.json"
MEAN_METRICS = ("ROUGE-L", "METEOR", "CIDEr-D")   # corpus value = mean of per-object values (METEOR: approx.)
BLEU_FIELDS = ("testlen", "reflen", "guess1", "guess2", "guess3", "guess4",
               "correct1", "correct2", "correct3", "correct4")
CACHE_VERSION = 1


# ----------------------------------------------------------------------------------------------- BLEU-4, exact
def _ngram_counts(words: Sequence[str], n: int) -> Counter:
    return Counter(tuple(words[i:i + n]) for i in range(len(words) - n + 1))


def bleu_statistics(candidate: str, references: Sequence[str]) -> np.ndarray:
    """(10,) = [c, r, guess_1..4, correct_1..4] of one tokenised candidate against its tokenised references, as
    pycocoevalcap's ``cook_test`` with option "closest" makes them (r: the reference length closest to c)."""
    words = candidate.split()
    refs = [r.split() for r in references]
    if not refs:
        raise ValueError("bleu_statistics: no reference")
    c = len(words)
    r = min((abs(len(x) - c), len(x)) for x in refs)[1]
    out = np.zeros(10)
    out[0], out[1] = c, r
    for n in range(1, 5):
        out[1 + n] = max(0, c - n + 1)
        maxref: Counter = Counter()
        for x in refs:
            for g, k in _ngram_counts(x, n).items():
                maxref[g] = max(maxref[g], k)
        out[5 + n] = sum(min(k, maxref.get(g, 0)) for g, k in _ngram_counts(words, n).items())
    return out


def corpus_bleu4(stats: np.ndarray) -> np.ndarray:
    """Summed statistics (..., 10) → corpus BLEU-4 (...,) on the raw 0..1 scale, pycocoevalcap's formula."""
    stats = np.asarray(stats, dtype=float)
    c, r = stats[..., 0], stats[..., 1]
    log_p = sum(np.log((stats[..., 5 + n] + 1e-15) / (stats[..., 1 + n] + 1e-9)) for n in range(1, 5))
    bleu = np.exp(log_p / 4.0)
    ratio = (c + 1e-15) / (r + 1e-9)
    return np.where(ratio < 1, bleu * np.exp(1 - 1 / np.maximum(ratio, 1e-300)), bleu)


# ----------------------------------------------------------------------------------------------- one run
def predictions_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def score_objects(candidates: Mapping[str, str], references: Mapping[str, Sequence[str]],
                  scorer: Any = None) -> dict[str, Any]:
    """``{"keys", "bleu_stats" (n, 10), "ROUGE-L", "METEOR", "CIDEr-D" (n,), "corpus"}`` of one set of outputs,
    ×100, through :class:`crt_core.evaluation.metrics.Scorer` (one PTB-tokenizer and one METEOR start unless a
    ``scorer`` is given). ``corpus`` holds the scorer's own corpus values, for checking the recomputed ones."""
    own = scorer is None
    scorer = Scorer(spice="off") if own else scorer
    try:
        res = scorer.score(candidates, references, metrics=("BLEU4", *MEAN_METRICS))
    finally:
        if own:
            scorer.close()
    keys = sorted(candidates)
    cand_tok, ref_tok = res.tokens
    out: dict[str, Any] = {"keys": keys,
                           "bleu_stats": [bleu_statistics(cand_tok[k], ref_tok[k]).tolist() for k in keys],
                           "corpus": {m: float(res[m]) for m in ("BLEU4", *MEAN_METRICS)}}
    for m in MEAN_METRICS:
        out[m] = [float(res.per_sample[m][k]) for k in keys]
    return out


def run_object_scores(run_dir: str | Path, scorer: Any = None, write: bool = True) -> dict[str, Any]:
    """The per-object scores of one run (see the module docstring), from ``RUN/object_scores.json`` when it
    matches the current ``predictions.jsonl`` (by SHA-256), else computed from it (and written unless
    ``write`` is False)."""
    run_dir = Path(run_dir)
    pred_path = run_dir / "predictions.jsonl"
    sha = predictions_sha256(pred_path) if pred_path.is_file() else None
    cache = run_dir / OBJECT_SCORES_FILE
    if sha is not None and cache.is_file():
        try:
            stored = json.loads(cache.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError):
            stored = {}
        if stored.get("predictions_sha256") == sha and stored.get("version") == CACHE_VERSION:
            return stored
    rows = load_predictions(pred_path, required=("prediction", "references"))
    scored = score_objects({k: r["prediction"] for k, r in rows.items()},
                           {k: list(r["references"]) for k, r in rows.items()}, scorer=scorer)
    scored.update({"version": CACHE_VERSION, "predictions_sha256": sha, "unit": "object",
                   "note": "per (image, object), ×100; BLEU-4 as n-gram statistics (corpus value exact), "
                           "METEOR per sentence (its corpus value approximated by their mean)"})
    if write:
        atomic_write_text(cache, json.dumps(scored, separators=(",", ":")))
    return scored


def object_vectors(scores: Mapping[str, Any], metric: str) -> dict[str, np.ndarray]:
    """{key: vector} whose sum over any set of objects gives that set's corpus ``metric`` through
    :func:`metric_statistic`: the 10 BLEU statistics for BLEU4, [score, 1] for the mean metrics."""
    if metric == "BLEU4":
        return {k: np.asarray(v, dtype=float) for k, v in zip(scores["keys"], scores["bleu_stats"])}
    if metric not in MEAN_METRICS:
        raise KeyError(f"object_vectors: no per-object scores for {metric!r} (have BLEU4, {', '.join(MEAN_METRICS)})")
    return {k: np.array([float(v), 1.0]) for k, v in zip(scores["keys"], scores[metric])}


def metric_statistic(metric: str):
    """The function from summed :func:`object_vectors` (..., d) to the corpus value (...,) on the ×100 scale."""
    if metric == "BLEU4":
        return lambda s: 100.0 * corpus_bleu4(s)
    return lambda s: s[..., 0] / s[..., 1]
