"""Timing helpers shared by the benchmarks (:mod:`crt_core.bench.suite`, :mod:`crt_core.bench.training`)."""
from __future__ import annotations

import time
from typing import Any, Callable

import torch

from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_TARGET, FeatureBatch


def random_feature_batch(batch_size: int, n_regions: int, feat_dim: int, seed: int = 0,
                         device: str | torch.device = "cpu") -> FeatureBatch:
    """A FeatureBatch of random features and boxes, roles [targ, dest, cont...], no padding."""
    g = torch.Generator().manual_seed(seed)
    xy = torch.rand(batch_size, n_regions, 2, generator=g) * 0.7
    boxes = torch.cat([xy, xy + 0.05 + torch.rand(batch_size, n_regions, 2, generator=g) * 0.25], dim=-1)
    roles = torch.full((batch_size, n_regions), ROLE_CONTEXT, dtype=torch.long)
    roles[:, 0], roles[:, 1] = ROLE_TARGET, ROLE_DESTINATION
    feats = torch.randn(batch_size, n_regions, feat_dim, generator=g)
    return FeatureBatch(feats, boxes, roles).to(device)


def best_time(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> float:
    """Best-of-``repeats`` seconds per call (the minimum is the least disturbed by background load)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def interleaved_times(fns: dict[str, Callable[[], Any]], repeats: int, warmup: int = 2) -> dict[str, float]:
    """Best-of-``repeats`` seconds per call of each function, calls interleaved so that background load (other
    processes on the same cores) hits all alike; the minimum is the least disturbed estimate."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {k: min(v) for k, v in times.items()}
