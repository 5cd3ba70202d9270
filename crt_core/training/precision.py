"""bf16 autocast: where the hardware has it, and what a run uses.

``TrainConfig.bf16``: ``False`` (fp32), ``True`` (bf16 autocast on CUDA and on any CPU: the CPU path is the
same autocast code as CUDA's, slow without native bf16) or ``"auto"`` (bf16 where the device has native bf16:
a CUDA GPU that supports it, a CPU with AMX-BF16 or AVX512-BF16). Every run records the resolved choice and why
(summary ``bf16``, ``bf16_note``). The parity test in tests/test_bf16.py checks that a bf16 loss curve follows
fp32's.
"""
from __future__ import annotations

from pathlib import Path

import torch

CPU_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def cpu_bf16_support() -> tuple[bool, str]:
    """(native bf16 on this CPU?, why): torch's CPU capability (AVX512 / AMX builds) plus /proc/cpuinfo flags."""
    capability = ""
    try:
        capability = str(torch.backends.cpu.get_cpu_capability())
    except (AttributeError, RuntimeError):
        pass
    flags: set[str] = set()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text(errors="replace").splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    found = [f for f in CPU_BF16_FLAGS if f in flags]
    if found and capability.upper().startswith("AVX512"):
        return True, f"cpu {capability} with {'+'.join(found)}"
    if found:
        return False, f"cpu flags {'+'.join(found)} but torch capability {capability or 'unknown'}"
    return False, f"cpu without {'/'.join(CPU_BF16_FLAGS)} (torch capability {capability or 'unknown'})"


def resolve_bf16(setting: bool | str, device: torch.device) -> tuple[bool, str]:
    """``TrainConfig.bf16`` on ``device`` → (use bf16 autocast?, note for the run's record)."""
    if setting is False or setting in ("false", "off", 0):
        return False, "fp32 (train.bf16=false)"
    if setting not in (True, "auto", "true", "on", 1):
        raise ValueError(f"train.bf16 must be true, false or 'auto', got {setting!r}")
    if device.type == "cuda":
        ok = torch.cuda.is_bf16_supported()
        return ok, "cuda bf16 autocast" if ok else "fp32: this GPU has no bf16"
    if device.type != "cpu":
        return False, f"fp32: no bf16 autocast on {device.type}"
    native, why = cpu_bf16_support()
    if setting == "auto":
        return native, ("cpu bf16 autocast: " if native else "fp32: ") + why
    return True, "cpu bf16 autocast (forced by train.bf16=true): " + why
