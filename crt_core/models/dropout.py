"""Dropout (Srivastava et al., JMLR 2014) with a faster mask on the CPU; the same function as ``F.dropout``.

Training zeroes each element with probability p and scales the kept ones by 1 / (1 − p), so the expectation of
every element is unchanged; evaluation is the identity.

Why a second implementation: on the CPU, ``F.dropout`` draws one Bernoulli number per element from the
Mersenne-Twister generator, about 2-3.5 ms for a (15, 32, 512) tensor on one AVX2 core. That was 13.5% of a
default-profile CRT training step (torch profiler, ``aten::bernoulli_``). Here one 64-bit draw
(``Tensor.random_``, the same global generator, so seeding and checkpointed RNG states work as before) gives
four 16-bit uniform integers, and an element is kept when its integer is at least ⌊p·2¹⁶⌉. The drop rate is then
p′ = ⌊p·2¹⁶⌉ / 2¹⁶ (|p′ − p| ≤ 2⁻¹⁷, 0.100006 for p = 0.1) and the kept elements are scaled by 1 / (1 − p′), so
the expectation is still exact. ``crt bench`` [9] times both side by side; ``tests/test_dropout.py`` checks the
drop rate, the expectation, the gradient and that evaluation is the identity.

On other devices (CUDA's Bernoulli kernel is fast) :func:`dropout` is ``F.dropout``.
"""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch
import torch.nn.functional as F
from torch import Tensor, nn

LEVELS = 1 << 16          # 16-bit uniform integers: four per 64-bit draw
_FAST_MASK = [True]       # False inside :func:`torch_dropout`


@contextmanager
def torch_dropout() -> Iterator[None]:
    """Inside this block :func:`dropout` is ``F.dropout`` on every device (the reference, for benchmarks)."""
    _FAST_MASK[0] = False
    try:
        yield
    finally:
        _FAST_MASK[0] = True


def drop_threshold(p: float) -> int:
    """The signed 16-bit threshold for drop rate ``p``: an element is kept when its integer is ≥ this."""
    return round(p * LEVELS) - LEVELS // 2


def effective_rate(p: float) -> float:
    """The drop rate the 16-bit mask realises for ``p``: p′ = ⌊p·2¹⁶⌉ / 2¹⁶."""
    return round(p * LEVELS) / LEVELS


def keep_mask(shape: torch.Size | tuple[int, ...], p: float, device: torch.device | str = "cpu") -> Tensor:
    """A bool mask of ``shape``, each element True (kept) with probability 1 − :func:`effective_rate` (p)."""
    n = 1
    for size in shape:
        n *= int(size)
    words = torch.empty((n + 3) // 4, dtype=torch.int64, device=device).random_(-(1 << 63), None)  # (⌈n/4⌉,)
    return words.view(torch.int16)[:n].view(shape) >= drop_threshold(p)


def dropout(x: Tensor, p: float, training: bool = True) -> Tensor:
    """``F.dropout(x, p, training)``, with the 16-bit mask of the module docstring on the CPU."""
    if not training or p == 0.0:
        return x
    if not _FAST_MASK[0] or not 0.0 <= p < 1.0 or x.device.type != "cpu" or not x.is_floating_point():
        return F.dropout(x, p, training)          # p = 1, CUDA and the rest: torch's own
    scale = 1.0 / (1.0 - effective_rate(p))
    return x * keep_mask(x.shape, p, x.device).to(x.dtype).mul_(scale)


class Dropout(nn.Dropout):
    """``nn.Dropout`` through :func:`dropout` (same parameters, none; same state dict, empty)."""

    def forward(self, x: Tensor) -> Tensor:
        if self.inplace:
            raise ValueError("crt_core.models.dropout.Dropout: inplace=True is not supported")
        return dropout(x, self.p, self.training)
