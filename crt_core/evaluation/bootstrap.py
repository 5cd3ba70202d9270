"""Paired bootstrap over test images: is one system's per-sample score above another's beyond chance?

Samples of one image are not independent (they share a scene), so the unit resampled is the **image**: draw
test images with replacement, take every sample of each drawn image for *both* systems (the same draws for both
sides), and recompute the difference of the means. The interval is the percentile interval of that difference
(Efron & Tibshirani 1993; as used for caption metrics by Koehn 2004, there over sentences).

:func:`paired_image_bootstrap` compares two per-sample scores (a mean metric). :func:`paired_seeds_bootstrap`
is the general form: each side is a list of runs (seeds), each run a per-sample *vector* whose sums over the
drawn samples give a corpus statistic (e.g. BLEU-4's n-gram counts); per resample, the statistic is computed
for every run on the same drawn images and averaged over that side's runs.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from crt_core.stage_timing import BOOTSTRAP, stage


def image_of(key: str) -> str:
    """``"12.png#3"`` → ``"12.png"``: the image a sample key belongs to."""
    return key.rsplit("#", 1)[0]


@stage(BOOTSTRAP)
def paired_image_bootstrap(a: Mapping[str, float], b: Mapping[str, float], n_boot: int = 2000,
                           level: float = 0.95, seed: int = 0) -> dict[str, float]:
    """Mean of ``a`` minus mean of ``b`` over their common keys, with a ``level`` percentile interval from
    resampling images. ``{"diff", "low", "high", "n_samples", "n_images"}``; ValueError when no key is shared."""
    keys = sorted(set(a) & set(b))
    if not keys:
        raise ValueError("paired_image_bootstrap: the two systems share no sample key")
    images = sorted({image_of(k) for k in keys})
    index = {im: i for i, im in enumerate(images)}
    diff_sum = np.zeros(len(images))                 # per image: sum of (a - b) and number of samples
    count = np.zeros(len(images))
    for k in keys:
        diff_sum[index[image_of(k)]] += float(a[k]) - float(b[k])
        count[index[image_of(k)]] += 1
    counts = image_draw_counts(len(images), n_boot, seed)                   # (n_boot, n_images)
    boot = (counts @ diff_sum) / (counts @ count)
    lo, hi = np.quantile(boot, [(1 - level) / 2, 1 - (1 - level) / 2])
    return {"diff": float(diff_sum.sum() / count.sum()), "low": float(lo), "high": float(hi),
            "n_samples": len(keys), "n_images": len(images)}


def image_draw_counts(n_images: int, n_boot: int, seed: int = 0) -> np.ndarray:
    """(n_boot, n_images): how often each image is drawn in each resample of ``n_images`` with replacement."""
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, n_images, size=(n_boot, n_images))
    counts = np.zeros((n_boot, n_images))
    np.add.at(counts, (np.repeat(np.arange(n_boot), n_images), draws.ravel()), 1.0)
    return counts


def _per_image(run: Mapping[str, np.ndarray], keys: Sequence[str], index: Mapping[str, int],
               n_images: int) -> np.ndarray:
    """(n_images, d): the sum of a run's sample vectors per image."""
    dim = len(np.atleast_1d(run[keys[0]]))
    out = np.zeros((n_images, dim))
    for k in keys:
        out[index[image_of(k)]] += np.atleast_1d(np.asarray(run[k], dtype=float))
    return out


@stage(BOOTSTRAP)
def paired_seeds_bootstrap(a: Sequence[Mapping[str, np.ndarray]], b: Sequence[Mapping[str, np.ndarray]],
                           statistic: Callable[[np.ndarray], np.ndarray], n_boot: int = 2000,
                           level: float = 0.95, seed: int = 0) -> dict[str, float]:
    """Side a minus side b of ``statistic`` (summed sample vectors (..., d) → value (...,)), each side the mean
    over its runs, on the samples every run of both sides has; a ``level`` percentile interval from resampling
    images (the same draws for every run of both sides). ``{"diff", "a", "b", "low", "high", "n_samples",
    "n_images", "n_boot"}``; ValueError when a side has no run or the runs share no sample key."""
    if not a or not b:
        raise ValueError("paired_seeds_bootstrap: each side needs at least one run")
    shared = set(a[0])
    for run in (*a, *b):
        shared &= set(run)
    keys = sorted(shared)
    if not keys:
        raise ValueError("paired_seeds_bootstrap: the runs share no sample key")
    images = sorted({image_of(k) for k in keys})
    index = {im: i for i, im in enumerate(images)}
    counts = image_draw_counts(len(images), n_boot, seed)                       # (n_boot, n_images)

    def side(runs: Sequence[Mapping[str, np.ndarray]]) -> tuple[float, np.ndarray]:
        per = [_per_image(r, keys, index, len(images)) for r in runs]          # each (n_images, d)
        point = float(np.mean([statistic(p.sum(axis=0)) for p in per]))
        boot = np.mean([statistic(counts @ p) for p in per], axis=0)           # (n_boot,)
        return point, boot

    pa, ba = side(a)
    pb, bb = side(b)
    lo, hi = np.quantile(ba - bb, [(1 - level) / 2, 1 - (1 - level) / 2])
    return {"diff": pa - pb, "a": pa, "b": pb, "low": float(lo), "high": float(hi), "n_samples": len(keys),
            "n_images": len(images), "n_boot": n_boot}


@stage(BOOTSTRAP)
def bootstrap_ci(values: np.ndarray, n_boot: int = 2000, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean. NaN when there are no finite values."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(n_boot, len(values)), replace=True).mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)
