"""``train.bf16="auto"`` on a CPU: bf16 autocast only where ``crt bench`` measured a gain on this CPU model.

Why by measurement: whether bf16 autocast pays on a CPU depends on the hardware, and the flags alone do not say
by how much. On the 2-core AVX2-only AMD EPYC a default-size CRT step under bf16 ran at 0.42× the fp32 speed;
on AMX machines it gains (ResNet-50 features 4.0×, the paper-size CRT step 1.5×).

The measurement: ``crt bench`` times one optimiser step of every method at the default model size in fp32 and
under bf16 autocast, interleaved in one run (:mod:`crt_core.bench.training`), and records per CPU model the
geometric mean of the per-method speedups (fp32 time / bf16 time) in :func:`measurement_file`: a small JSON
under the user's cache folder, ``$XDG_CACHE_HOME/crt_core/bf16_cpu.json`` (``~/.cache`` when unset), or the
path in ``$CRT_BF16_FILE``. It is kept outside the clone on purpose: it describes the machine, not the results,
and outlives a fresh clone. Rerunning ``crt bench`` replaces the CPU model's entry.

The decision (:func:`decide_cpu_bf16`):

- measured on this CPU model: bf16 when the speedup is at least :data:`MIN_GAIN`, else fp32 (a loss or a gain
  within noise);
- not measured: fp32, unless the CPU has AMX-BF16 (the one kind where the gain is known to be large).

CUDA is not decided here: ``"auto"`` on a GPU with bf16 is on (:func:`crt_core.training.precision.resolve_bf16`).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from crt_core.errors import UserError
from crt_core.paths import atomic_write_text
from crt_core.training.cpu_capability import CpuCapability

MIN_GAIN = 1.05          # bf16 must be at least 5 % faster than fp32 (smaller differences are within noise)
FILE_ENV = "CRT_BF16_FILE"
FILE_FORMAT = 1


@dataclass(frozen=True)
class Bf16Measurement:
    """One ``crt bench`` measurement of bf16 against fp32 on a CPU model: ``speedup`` is fp32 time / bf16 time
    (> 1: bf16 faster), ``fp32_ms`` / ``bf16_ms`` the summed step times behind it, ``step`` what was timed,
    ``torch`` and ``threads`` the setting, ``measured_at`` an ISO time."""

    cpu_model: str
    speedup: float
    fp32_ms: float
    bf16_ms: float
    step: str
    torch: str
    threads: int
    measured_at: str


def measurement_file() -> Path:
    """Where the measurements are kept: ``$CRT_BF16_FILE``, else the user's cache folder."""
    if os.environ.get(FILE_ENV):
        return Path(os.environ[FILE_ENV])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "crt_core" / "bf16_cpu.json"


def decide_cpu_bf16(cap: CpuCapability, measured: Bf16Measurement | None) -> tuple[bool, str]:
    """(bf16 autocast for ``train.bf16=auto`` on this CPU?, why). A measurement of this CPU model decides
    (speedup ≥ :data:`MIN_GAIN`); without one, AMX-BF16 means on and anything else off."""
    if measured is not None:
        verdict = measured.speedup >= MIN_GAIN
        return verdict, (f"{'cpu bf16 autocast' if verdict else 'fp32'}: crt bench measured bf16 at "
                         f"{measured.speedup:.2f}× the fp32 speed on {cap.model} ({measured.measured_at}; "
                         f"on from {MIN_GAIN:.2f}×)")
    if cap.amx:
        return True, f"cpu bf16 autocast: AMX-BF16, not measured yet (run crt bench) ({cap.describe()})"
    return False, f"fp32: no measurement of bf16 on this CPU and no AMX-BF16 (run crt bench) ({cap.describe()})"


def _read_file(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {"format": FILE_FORMAT, "cpus": {}}
    except json.JSONDecodeError as err:
        raise UserError(f"{path}: line {err.lineno}: not valid JSON ({err.msg}); delete it or rerun crt bench"
                        ) from None
    if not isinstance(data, dict) or not isinstance(data.get("cpus"), dict):
        raise UserError(f"{path}: field 'cpus' is missing or not an object; delete the file or rerun crt bench")
    return data


def _measurement(path: Path, model: str, entry: Any) -> Bf16Measurement:
    where = f"{path}: field 'cpus.{model}"
    if not isinstance(entry, dict):
        raise UserError(f"{where}' is {entry!r}, not an object; delete the file or rerun crt bench")
    for name in ("speedup", "fp32_ms", "bf16_ms"):
        value = entry.get(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise UserError(f"{where}.{name}' is {value!r}, not a positive number; delete the file or rerun "
                            "crt bench")
    fields = {k: entry.get(k) for k in Bf16Measurement.__dataclass_fields__}
    return Bf16Measurement(**{**fields, "cpu_model": model, "speedup": float(entry["speedup"]),
                              "fp32_ms": float(entry["fp32_ms"]), "bf16_ms": float(entry["bf16_ms"]),
                              "step": str(fields["step"] or ""), "torch": str(fields["torch"] or ""),
                              "threads": int(fields["threads"] or 0),
                              "measured_at": str(fields["measured_at"] or "unknown time")})


def load_measurement(model: str, path: Path | None = None) -> Bf16Measurement | None:
    """The recorded measurement of CPU ``model`` (None when there is none); UserError naming the file and the
    field when the file is malformed."""
    path = path or measurement_file()
    entry = _read_file(path)["cpus"].get(model)
    return None if entry is None else _measurement(path, model, entry)


def record_measurement(measured: Bf16Measurement, path: Path | None = None) -> Path:
    """Save ``measured`` as its CPU model's entry (other models' entries kept; written atomically)."""
    path = path or measurement_file()
    data = _read_file(path)
    entry = asdict(measured)
    data["cpus"][entry.pop("cpu_model")] = entry
    data["format"] = FILE_FORMAT
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(data, indent=1, sort_keys=True) + "\n")
    return path
