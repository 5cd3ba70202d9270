"""bf16 autocast: where the hardware has it, and what a run uses.

``TrainConfig.bf16``: ``False`` (fp32), ``True`` (bf16 autocast on CUDA and on any CPU: the CPU path is the
same autocast code as CUDA's, slow without native bf16) or ``"auto"``: on a CUDA GPU that supports bf16, on;
on a CPU, by measurement (:mod:`crt_core.training.bf16_auto`): bf16 only where ``crt bench`` measured a gain on
this CPU model, and where nothing was measured, off unless the CPU has AMX-BF16. Every run records the
resolved choice and why (summary ``bf16``, ``bf16_note``). The parity test in tests/test_bf16.py checks that a
bf16 loss curve follows fp32's.
"""
from __future__ import annotations

import torch

from crt_core.training.bf16_auto import decide_cpu_bf16, load_measurement
from crt_core.training.cpu_capability import NATIVE_BF16_FLAGS, read_cpu_capability

CPU_BF16_FLAGS = NATIVE_BF16_FLAGS


def cpu_bf16_support() -> tuple[bool, str]:
    """(native bf16 on this CPU?, why): AMX-BF16 / AVX512-BF16 flags together with an AVX512 build of torch's
    CPU kernels (:func:`crt_core.training.cpu_capability.read_cpu_capability`). Says what the hardware has, not
    whether bf16 is faster here: that is measured (:mod:`crt_core.training.bf16_auto`)."""
    cap = read_cpu_capability()
    capability = cap.torch_capability
    found = [f for f in CPU_BF16_FLAGS if f in cap.flags]
    if found and capability.upper().startswith("AVX512"):
        return True, f"cpu {capability} with {'+'.join(found)}"
    if found:
        return False, f"cpu flags {'+'.join(found)} but torch capability {capability or 'unknown'}"
    return False, f"cpu without {'/'.join(CPU_BF16_FLAGS)} (torch capability {capability or 'unknown'})"


def resolve_bf16(setting: bool | str, device: torch.device) -> tuple[bool, str]:
    """``TrainConfig.bf16`` on ``device`` → (use bf16 autocast?, note for the run's record). ``"auto"``: on CUDA
    with bf16; on a CPU the measured decision (:func:`crt_core.training.bf16_auto.decide_cpu_bf16`)."""
    if setting is False or setting in ("false", "off", 0):
        return False, "fp32 (train.bf16=false)"
    if setting not in (True, "auto", "true", "on", 1):
        raise ValueError(f"train.bf16 must be true, false or 'auto', got {setting!r}")
    if device.type == "cuda":
        ok = torch.cuda.is_bf16_supported()
        return ok, "cuda bf16 autocast" if ok else "fp32: this GPU has no bf16"
    if device.type != "cpu":
        return False, f"fp32: no bf16 autocast on {device.type}"
    if setting == "auto":
        cap = read_cpu_capability()
        return decide_cpu_bf16(cap, load_measurement(cap.model))
    return True, "cpu bf16 autocast (forced by train.bf16=true): " + cpu_bf16_support()[1]
