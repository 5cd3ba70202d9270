"""Paired bootstrap over test images: is one system's per-sample score above another's beyond chance?

Samples of one image are not independent (they share a scene), so the unit resampled is the **image**: draw
test images with replacement, take every sample of each drawn image for *both* systems (the same draws for both
sides), and recompute the difference of the means. The interval is the percentile interval of that difference
(Efron & Tibshirani 1993; as used for caption metrics by Koehn 2004, there over sentences).
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np


def image_of(key: str) -> str:
    """``"12.png#3"`` → ``"12.png"``: the image a sample key belongs to."""
    return key.rsplit("#", 1)[0]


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
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(images), size=(n_boot, len(images)))      # (n_boot, n_images)
    boot = diff_sum[draws].sum(axis=1) / count[draws].sum(axis=1)
    lo, hi = np.quantile(boot, [(1 - level) / 2, 1 - (1 - level) / 2])
    return {"diff": float(diff_sum.sum() / count.sum()), "low": float(lo), "high": float(hi),
            "n_samples": len(keys), "n_images": len(images)}
