"""crt_core.features.allocator: the glibc heap top padding that keeps feature extraction out of the kernel."""
from __future__ import annotations

import sys

import pytest

from crt_core.features import allocator


@pytest.fixture
def fresh(monkeypatch):
    monkeypatch.setattr(allocator, "_applied", None)
    return monkeypatch


def test_default_and_override(fresh):
    fresh.delenv(allocator.TOP_PAD_ENV, raising=False)
    assert allocator.top_pad_bytes() == allocator.DEFAULT_TOP_PAD
    fresh.setenv(allocator.TOP_PAD_ENV, "12345")
    assert allocator.top_pad_bytes() == 12345


@pytest.mark.parametrize("raw", ["1GB", "-1", "1.5"])
def test_bad_values_name_the_variable(fresh, raw):
    fresh.setenv(allocator.TOP_PAD_ENV, raw)
    with pytest.raises(ValueError, match=allocator.TOP_PAD_ENV):
        allocator.top_pad_bytes()


def test_zero_turns_it_off(fresh):
    fresh.setenv(allocator.TOP_PAD_ENV, "0")
    assert allocator.pad_heap_top() == 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt is Linux-only")
def test_applied_once_per_process(fresh):
    fresh.setenv(allocator.TOP_PAD_ENV, str(256 << 20))
    first = allocator.pad_heap_top()
    assert first in (0, 256 << 20)          # 0 only where the C library is not glibc
    fresh.setenv(allocator.TOP_PAD_ENV, "0")
    assert allocator.pad_heap_top() == first  # the first call decides; later calls do not re-read
