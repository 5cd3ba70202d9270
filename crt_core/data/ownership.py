"""Data folders are read-only to the tool unless they are ours.

The synthetic generator writes only into a folder that is empty (or absent) or that it marked as its own: it
drops :data:`MARKER` into the folder *before* writing anything else, so a generation killed half-way is still
recognised as ours. A folder holding anything else (a real PFN-PIC folder, a user's files) is never written to:
:func:`check_generation_target` raises :class:`NotOurFolder` with what to do instead. Folders made before the
marker existed are recognised by the generator's own stamp files.
"""
from __future__ import annotations

import json
from pathlib import Path

from crt_core.errors import UserError

MARKER = ".crt-synthetic"
# Files only the synthetic generator writes (folders generated before MARKER existed carry these).
OUR_STAMPS = ("synthetic_config.json", "synthetic_stats.json")


class NotOurFolder(UserError):
    """A folder the generator was asked to write into holds data it did not make."""


def is_ours(folder: str | Path) -> bool:
    folder = Path(folder)
    return any((folder / name).is_file() for name in (MARKER, *OUR_STAMPS))


def check_generation_target(folder: str | Path) -> None:
    """Raise :class:`NotOurFolder` unless ``folder`` is absent, empty or marked as made by the generator."""
    folder = Path(folder)
    if not folder.exists():
        return
    if not folder.is_dir():
        raise NotOurFolder(f"{folder}: not a folder; the synthetic data needs an empty folder")
    if is_ours(folder) or not any(folder.iterdir()):
        return
    real = (folder / "en.train.jsonl").is_file() or (folder / "en.validation.jsonl").is_file()
    what = "PFN-PIC-format data" if real else "files"
    raise NotOurFolder(
        f"{folder}: holds {what} that the synthetic generator did not make (no {MARKER} marker); data folders are "
        f"read-only to crt. To train on it set data.source=pfnpic (--set data.source=pfnpic); to generate "
        f"synthetic data point data.data_root (or --out) at an empty or new folder.")


def mark_as_ours(folder: str | Path) -> None:
    """Create ``folder`` and put the marker in it (call before writing any generated file)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    marker = folder / MARKER
    if not marker.is_file():
        marker.write_text(json.dumps({"made_by": "crt_core.data.synth.generate_dataset"}) + "\n", encoding="utf-8")
