"""``crt bench``'s bf16 choice: the CPU's capability, and bf16 against fp32 for the training step, side by side.

The step is the one ``train.bf16`` changes: one optimiser step of each method at the ``default`` model size,
fp32 and bf16 autocast interleaved in one run (the rows of
:func:`crt_core.bench.training.bench_training_throughput`, not timed again here). Their speedups (fp32 time /
bf16 time) are summarised by the geometric mean, the one number that decides ``train.bf16=auto`` on this CPU
model; :func:`bf16_choice` records it (:func:`crt_core.training.bf16_auto.record_measurement`) where
``record`` is set, which ``crt bench`` does.
"""
from __future__ import annotations

import math
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import torch

from crt_core.training.bf16_auto import MIN_GAIN, Bf16Measurement, decide_cpu_bf16, record_measurement
from crt_core.training.cpu_capability import CpuCapability, read_cpu_capability

PROFILE = "default"      # the model size the CPU profiles train at


def bf16_choice(throughput: dict[str, Any], cap: CpuCapability | None = None, record: bool = False,
                path: Path | None = None) -> dict[str, Any]:
    """The CPU's capability, the ``default``-size fp32 and bf16 step times of ``throughput`` per method and
    summed, their geometric-mean speedup and the resulting ``train.bf16=auto`` decision; with ``record``, the
    measurement is saved for this CPU model (``path``: default
    :func:`crt_core.training.bf16_auto.measurement_file`). ValueError when ``throughput`` has no default rows."""
    rows = throughput.get(PROFILE)
    if not isinstance(rows, dict) or not rows:
        raise ValueError(f"training throughput: no {PROFILE!r} rows to decide bf16 from (got {sorted(throughput)})")
    cap = cap or read_cpu_capability()
    speedups = [r["bf16_speedup"] for r in rows.values()]
    ratio = math.exp(sum(math.log(s) for s in speedups) / len(speedups))
    fp32_ms = sum(r["fp32_ms_per_step"] for r in rows.values())
    bf16_ms = sum(r["bf16_ms_per_step"] for r in rows.values())
    measured = Bf16Measurement(cpu_model=cap.model, speedup=ratio, fp32_ms=fp32_ms, bf16_ms=bf16_ms,
                               step=f"one Adam step per method ({', '.join(rows)}), {PROFILE} size",
                               torch=torch.__version__, threads=torch.get_num_threads(),
                               measured_at=datetime.now(timezone.utc).isoformat(timespec="seconds"))
    use, why = decide_cpu_bf16(cap, measured)
    out: dict[str, Any] = {"cpu": cap.to_dict(), "profile": PROFILE,
                           "per_method": {m: {"fp32_ms": r["fp32_ms_per_step"], "bf16_ms": r["bf16_ms_per_step"],
                                              "bf16_speedup": r["bf16_speedup"]} for m, r in rows.items()},
                           "fp32_ms": fp32_ms, "bf16_ms": bf16_ms, "bf16_speedup": ratio, "min_gain": MIN_GAIN,
                           "auto_uses_bf16": use, "why": why, "recorded_in": None}
    if record:
        out["recorded_in"] = str(record_measurement(measured, path))
    return out


def format_bf16_choice(d: dict[str, Any]) -> list[str]:
    """The report lines of :func:`bf16_choice`."""
    cap = CpuCapability(d["cpu"]["model"], tuple(d["cpu"]["flags"]), d["cpu"]["torch_capability"])
    per = ", ".join(f"{m} {r['fp32_ms']:.0f} | {r['bf16_ms']:.0f} ms" for m, r in d["per_method"].items())
    lines = [f"[8] bf16 for train.bf16=auto on this CPU: {cap.describe()}",
             f"    {d['profile']}-size step, fp32 | bf16 autocast: {per}; total {d['fp32_ms']:.0f} | "
             f"{d['bf16_ms']:.0f} ms → bf16 {d['bf16_speedup']:.2f}× fp32 (geometric mean; on from "
             f"{d['min_gain']:.2f}×)",
             f"    train.bf16=auto here: {'bf16' if d['auto_uses_bf16'] else 'fp32'}"
             + (f" (recorded in {d['recorded_in']})" if d.get("recorded_in") else " (not recorded)")]
    return lines
