"""The C heap's top padding, for loops that allocate and free large tensors (the backbone's feature extraction).

By default glibc gives a large freed block at the top of the heap back to the kernel, and the next batch's
activations fault the same pages in again, zeroed: the time goes to the kernel, not to the convolutions. With
``M_TOP_PAD`` glibc keeps that much spare memory at the heap top instead (``mallopt(3)``).

Measured on this project's 2-core AMD EPYC CPU (AVX2), ``build_feature_store`` on 3 default images (crops and
grid, EfficientNet-Lite0, one thread), twice each: glibc's default 31.7 / 28.6 s wall (sys 10.9 / 9.6 s), 1 GiB
**12.4 / 11.6 s (sys 1.4 / 1.0 s)**, bit-identical features (only where freed memory goes changes). Smaller pads,
set through ``MALLOC_TOP_PAD_`` in an earlier, more loaded run of the same images: 64 MiB 44.3 s (sys 19.9 s),
256 MiB 34.7 s (sys 15.4 s), 1 GiB 12.1 s (sys 1.1 s). The cost is up to ``top_pad`` bytes of memory that stays with the process after extraction. A
training step does not gain (SAT and CRT default steps measured within noise of each other, both settings
interleaved in one process), so only :func:`crt_core.features.cache.build_feature_store` calls it.

``CRT_MALLOC_TOP_PAD`` (bytes; ``0`` turns it off) overrides the default. Other C libraries (musl, macOS) and
non-Linux systems are left alone.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

TOP_PAD_ENV = "CRT_MALLOC_TOP_PAD"
DEFAULT_TOP_PAD = 1 << 30          # 1 GiB, the smallest of the measured settings that removes the kernel time
_M_TOP_PAD = -2                    # glibc's malloc.h
_applied: int | None = None


def top_pad_bytes() -> int:
    """The padding to ask for: ``$CRT_MALLOC_TOP_PAD`` (a non-negative integer) or :data:`DEFAULT_TOP_PAD`."""
    raw = os.environ.get(TOP_PAD_ENV, "").strip()
    if not raw:
        return DEFAULT_TOP_PAD
    try:
        value = int(raw)
    except ValueError:
        raise ValueError(f"environment variable {TOP_PAD_ENV}: {raw!r} is not an integer number of bytes") from None
    if value < 0:
        raise ValueError(f"environment variable {TOP_PAD_ENV}: {value} is negative")
    return value


def pad_heap_top() -> int:
    """Set glibc's ``M_TOP_PAD`` once per process (no-op when unsupported or off). Returns the bytes set (0: none)."""
    global _applied
    if _applied is not None:
        return _applied
    _applied = 0
    wanted = top_pad_bytes()
    if wanted == 0 or not sys.platform.startswith("linux"):
        return 0
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):        # not glibc
        return 0
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    if mallopt(_M_TOP_PAD, min(wanted, 2**31 - 1)) == 1:
        _applied = wanted
    return _applied
