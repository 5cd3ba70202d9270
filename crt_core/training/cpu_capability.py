"""What this CPU offers for bf16: its model name, the instruction-set flags that decide bf16 speed, and torch's
CPU capability.

Read from ``/proc/cpuinfo`` (Linux), else from ``lscpu``'s output; a machine with neither gets the platform's
processor name and no flags. The flags of interest are :data:`FLAGS_OF_INTEREST`: AVX2 (the common floor),
AVX512F, AVX512-BF16 (bf16 dot products) and AMX (``amx_tile`` plus ``amx_bf16``: the tile unit with bf16
matrix multiplies, where bf16 autocast pays on a CPU).
"""
from __future__ import annotations

import platform
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import torch

FLAGS_OF_INTEREST = ("avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16")
NATIVE_BF16_FLAGS = ("amx_bf16", "avx512_bf16")
CPUINFO = Path("/proc/cpuinfo")


@dataclass(frozen=True)
class CpuCapability:
    """One CPU as the bf16 decision sees it: ``model`` (the model name), ``flags`` (those of
    :data:`FLAGS_OF_INTEREST` it has, in that order) and ``torch_capability`` (``torch.backends.cpu``'s, e.g.
    "AVX2", "AVX512")."""

    model: str
    flags: tuple[str, ...]
    torch_capability: str

    @property
    def amx(self) -> bool:
        """AMX with bf16 matrix multiplies (``amx_bf16``; ``amx_tile`` alone has no bf16)."""
        return "amx_bf16" in self.flags

    @property
    def native_bf16(self) -> bool:
        """Any bf16 arithmetic in hardware (AMX-BF16 or AVX512-BF16)."""
        return any(f in self.flags for f in NATIVE_BF16_FLAGS)

    def describe(self) -> str:
        """"AMD EPYC: avx2 (no avx512f, avx512_bf16, amx_tile, amx_bf16), torch AVX2"."""
        missing = [f for f in FLAGS_OF_INTEREST if f not in self.flags]
        has = ", ".join(self.flags) or "none of " + "/".join(FLAGS_OF_INTEREST)
        lack = f" (no {', '.join(missing)})" if missing and self.flags else ""
        return f"{self.model}: {has}{lack}, torch {self.torch_capability or 'unknown'}"

    def to_dict(self) -> dict[str, object]:
        return {"model": self.model, "flags": list(self.flags), "torch_capability": self.torch_capability,
                "amx": self.amx, "native_bf16": self.native_bf16}


def parse_cpu_text(text: str) -> tuple[str | None, set[str]]:
    """(model name, every flag) from ``/proc/cpuinfo`` or ``lscpu`` text: the first ``model name`` and
    ``flags`` lines (``Model name:`` / ``Flags:`` in lscpu), case-insensitive; None / empty when absent."""
    model, flags = None, set()
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if not sep:
            continue
        key = key.strip().lower()
        if key == "model name" and model is None and value.strip():
            model = value.strip()
        elif key == "flags" and not flags:
            flags = set(value.split())
    return model, flags


def _torch_capability() -> str:
    try:
        return str(torch.backends.cpu.get_cpu_capability())
    except (AttributeError, RuntimeError):
        return ""


def _lscpu_text() -> str:
    exe = shutil.which("lscpu")
    if exe is None:
        return ""
    try:
        return subprocess.run([exe], capture_output=True, text=True, timeout=10, check=False).stdout
    except (OSError, subprocess.SubprocessError):
        return ""


def read_cpu_capability(cpuinfo: Path = CPUINFO) -> CpuCapability:
    """This machine's :class:`CpuCapability` (``cpuinfo`` first, then ``lscpu``, then the platform name)."""
    text = ""
    try:
        text = cpuinfo.read_text(encoding="utf-8", errors="replace")
    except OSError:
        pass
    model, flags = parse_cpu_text(text)
    if model is None or not flags:
        lmodel, lflags = parse_cpu_text(_lscpu_text())
        model, flags = model or lmodel, flags or lflags
    model = model or platform.processor() or platform.machine() or "unknown CPU"
    return CpuCapability(model, tuple(f for f in FLAGS_OF_INTEREST if f in flags), _torch_capability())
