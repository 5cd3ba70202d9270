"""Checkpoint I/O: safe saving and loading, clear errors on corrupt files, and the capture/restore of every RNG
state.

A checkpoint is one ``torch.save`` dict (see :func:`crt_core.training.train_run` for what it holds). Writes go
through :func:`crt_core.paths.atomic_write_bytes`: the bytes go to a temporary file in the same folder, which is
flushed and fsync'ed and then moved over the target with ``os.replace`` (and the folder is fsync'ed), so a run
killed at any moment (SIGKILL included) leaves either the old file or the new one, never half of one.

**Loading runs no code**: files are read with ``torch.load(weights_only=True)``, PyTorch's restricted unpickler
that builds only tensors and plain containers (dict, list, tuple, str, numbers, None). So a checkpoint stores
only plain types (:func:`to_plain` converts numpy values and paths on the way in); a crafted file whose pickle
would call a function is rejected as :class:`CheckpointError` before anything in it runs.

Each save writes the file's sha256 beside it (``best.pt.sha256``), and loading checks it, as it checks the sha256
an exported model's ``export.json`` records: a damaged file that would still unpickle is refused, never decoded.

A file that cannot be read back (truncated, garbage, a different kind of file, missing keys) raises
:class:`CheckpointError` naming the file: a run never silently restarts from scratch over a broken checkpoint.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from crt_core.errors import UserError
from crt_core.paths import atomic_write_bytes, sha256_file
from crt_core.stage_timing import CHECKPOINTS, stage

CHECKPOINT_FORMAT = "crt_core.checkpoint/1"
REQUIRED_KEYS = ("format", "config", "model")


class CheckpointError(UserError, RuntimeError):
    """A checkpoint file is unreadable, of another format, or inconsistent with the run asked for."""


def to_plain(obj: Any, where: str = "payload") -> Any:
    """``obj`` with numpy arrays as tensors, numpy scalars as Python numbers and paths as strings, so that
    ``torch.load(weights_only=True)`` reads it back; anything else that is not plain raises TypeError."""
    if obj is None or isinstance(obj, (bool, int, float, str, torch.Tensor)):
        return obj
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(obj).astype(np.int64) if obj.dtype == np.uint32 else obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, dict):
        return {k: to_plain(v, f"{where}.{k}") for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        items = [to_plain(v, f"{where}[{i}]") for i, v in enumerate(obj)]
        return items if isinstance(obj, list) else tuple(items)
    raise TypeError(f"{where}: a {type(obj).__name__} cannot go into a checkpoint (plain types only)")


DIGEST_SUFFIX = ".sha256"          # best.pt.sha256 beside best.pt: the sha256 of its bytes, written after it
MANIFEST_FILE = "export.json"      # an exported model folder's manifest (crt_core.experiments.export): files.*.sha256


@stage(CHECKPOINTS)
def save_checkpoint(path: str | Path, payload: dict[str, Any], digest: bool = True) -> None:
    """``torch.save`` ``payload`` (plus the format tag; plain types only, :func:`to_plain`) to ``path``
    atomically, and with ``digest`` its sha256 beside it (``<path>.sha256``, which :func:`load_checkpoint`
    checks; an exported model records it in its ``export.json`` instead). The old digest goes first, so a kill
    between the two writes leaves no digest, never a wrong one."""
    path = Path(path)
    buffer = io.BytesIO()
    torch.save(to_plain({"format": CHECKPOINT_FORMAT, **payload}), buffer)
    data = buffer.getvalue()
    digest_file = path.with_name(path.name + DIGEST_SUFFIX)
    digest_file.unlink(missing_ok=True)
    atomic_write_bytes(path, data)
    if digest:
        atomic_write_bytes(digest_file, (hashlib.sha256(data).hexdigest() + "\n").encode("ascii"))


def recorded_sha256(path: Path) -> tuple[str, str] | None:
    """(sha256, where it is recorded) for a checkpoint file: its ``<path>.sha256``, else the ``files`` entry of
    an ``export.json`` beside it; None when none is recorded."""
    digest_file = path.with_name(path.name + DIGEST_SUFFIX)
    if digest_file.is_file():
        return digest_file.read_text(encoding="ascii", errors="replace").strip(), str(digest_file)
    manifest = path.with_name(MANIFEST_FILE)
    if manifest.is_file():
        try:
            entry = json.loads(manifest.read_text(encoding="utf-8")).get("files", {}).get(path.name, {})
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            raise CheckpointError(f"{manifest}: not a valid export manifest (its files' sha256 cannot be "
                                  f"read); re-export the model with `crt export-model`") from None
        if isinstance(entry, dict) and isinstance(entry.get("sha256"), str):
            return entry["sha256"], f"{manifest}: field 'files.{path.name}.sha256'"
    return None


def check_recorded_sha256(path: Path) -> None:
    """:class:`CheckpointError` when ``path``'s bytes do not match the sha256 recorded beside it."""
    recorded = recorded_sha256(path)
    if recorded is None:
        return
    expected, where = recorded
    actual = sha256_file(path)
    if actual != expected:
        raise CheckpointError(f"{path}: checkpoint is corrupt or was changed after it was written: its sha256 "
                              f"{actual[:16]}... does not match {expected[:16]}... recorded in {where}; delete it "
                              f"to start the run afresh, or restore it (re-export an exported model)")


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`; any problem raises :class:`CheckpointError`.

    ``weights_only=True``: nothing in the file is executed; a file that needs more than tensors and plain
    containers (a crafted pickle, or a checkpoint of another program) is refused naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    size = path.stat().st_size
    if size == 0:
        raise CheckpointError(f"{path}: checkpoint is empty (0 bytes); delete it to start the run afresh")
    check_recorded_sha256(path)
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        lines = [ln.strip() for ln in str(err).splitlines() if "Unsupported" in ln or "GLOBAL" in ln]
        first = lines[0] if lines else "not a plain-types file"
        raise CheckpointError(f"{path}: refused to load: the file needs code or objects beyond tensors and plain "
                              f"types ({first}); it was not written by crt_core (or by an older version that "
                              f"pickled objects). Nothing in it was run. Only use checkpoints you trust; "
                              f"retrain to get a safe one") from None
    except Exception as err:  # torch raises many types for truncated/garbage files (RuntimeError, EOFError, ...)
        raise CheckpointError(f"{path}: checkpoint is corrupt or truncated ({size} bytes): "
                              f"{type(err).__name__}: {err}; delete it to start the run afresh") from None
    if not isinstance(payload, dict):
        raise CheckpointError(f"{path}: not a crt_core checkpoint (holds a {type(payload).__name__})")
    if payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: field 'format': expected {CHECKPOINT_FORMAT!r}, "
                              f"got {payload.get('format')!r}")
    missing = [k for k in REQUIRED_KEYS if k not in payload]
    if missing:
        raise CheckpointError(f"{path}: missing field(s) {missing}")
    return payload


# ----------------------------------------------------------------------------------------------------------------
# RNG states


def capture_rng_states() -> dict[str, Any]:
    """Every global RNG this process uses: python ``random``, numpy, torch CPU and (if present) every CUDA device."""
    states: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def restore_rng_states(states: dict[str, Any], source: str = "checkpoint") -> None:
    """Inverse of :func:`capture_rng_states`."""
    try:
        random.setstate(states["python"])
        name, keys, *rest = states["numpy"]
        np.random.set_state((name, np.asarray(keys.numpy() if isinstance(keys, torch.Tensor) else keys,
                                              dtype=np.uint32), *rest))
        torch.set_rng_state(states["torch"].cpu())
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"{source}: field 'rng': cannot restore RNG states ({err})") from None
    if "cuda" in states and torch.cuda.is_available():
        cuda_states = states["cuda"]
        if len(cuda_states) != torch.cuda.device_count():
            raise CheckpointError(f"{source}: field 'rng.cuda': {len(cuda_states)} CUDA RNG states saved, "
                                  f"this machine has {torch.cuda.device_count()} devices")
        torch.cuda.set_rng_state_all([s.cpu() for s in cuda_states])


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch (CPU and CUDA)."""
    random.seed(seed)
    np.random.seed(seed % (2 ** 32))
    torch.manual_seed(seed)
