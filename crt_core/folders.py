"""Output folders: a command writes only into a folder it made, or an empty one.

Every command that writes a folder (a run, an exported model, an augmented dataset, the split manifest, the
human-study sheets, the executed notebooks) first calls :func:`claim_folder`. That returns when the folder is
absent, empty, or already marked as ours *for the same kind*, and writes the marker :data:`MARKER` into it before
anything else is written, so a command killed half-way still leaves a folder we recognise. Otherwise it raises
:class:`FolderRefused` (a :class:`~crt_core.errors.UserError`, exit 2) naming the folder and the option that picks
it, when the folder

- is the command's own input, or lies inside it (``crt augment --data D --out D`` would replace ``D``'s own
  ``en.train.jsonl``);
- holds files we did not make (no marker: another user's dataset, a folder of notes);
- is ours but of another kind (a dataset where a run folder is expected);
- is a file.

Folders made before the marker existed are recognised by a ``legacy`` test of the caller (a run folder's
``config.json`` with its data fingerprint, a model folder's ``export.json``), and are then marked.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Callable, Iterable

from crt_core.errors import UserError
from crt_core.paths import atomic_write_text

MARKER = ".crt-folder.json"


class FolderRefused(UserError):
    """A command was pointed at a folder it must not write into."""


def folder_kind(folder: str | Path) -> str | None:
    """The kind recorded in ``folder``'s marker (``"run"``, ``"model"`` ...), or None when it has none."""
    marker = Path(folder) / MARKER
    if not marker.is_file():
        return None
    try:
        kind = json.loads(marker.read_text(encoding="utf-8")).get("kind")
    except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
        return None
    return kind if isinstance(kind, str) else None


# Files that tell what a folder without our marker holds, for the refusal's message.
_TELLTALES = ((".crt-synthetic", "a synthetic dataset"), ("en.train.jsonl", "a PFN-PIC-format dataset"),
              ("en.validation.jsonl", "a PFN-PIC-format dataset"))


def _contents(folder: Path) -> str:
    for name, what in _TELLTALES:
        if (folder / name).exists():
            return f"holds {what} ({name})"
    return "holds files crt did not make"


def _inside(path: Path, folder: Path) -> bool:
    """Is ``path`` the folder itself or somewhere under it (both resolved)?"""
    return path == folder or folder in path.parents


def claim_folder(folder: str | Path, kind: str, option: str, inputs: Iterable[tuple[str, str | Path]] = (),
                 legacy: Callable[[Path], bool] | None = None) -> Path:
    """Make ``folder`` ours for ``kind`` (created, marker written) or raise :class:`FolderRefused`.

    ``option`` is the flag that chose the folder (``--out``, ``--run-dir``), named in every refusal. ``inputs`` are
    the command's ``(option, path)`` inputs, which the folder may neither be nor lie inside. ``legacy(folder)`` says
    whether a folder without a marker was made by an older version of this command (it is then marked)."""
    folder = Path(folder)
    real = Path(os.path.realpath(folder))
    for in_option, in_path in inputs:
        source = Path(os.path.realpath(in_path))
        if _inside(real, source):
            raise FolderRefused(f"{option} {folder}: is {'' if real == source else 'inside '}the input "
                                f"{in_option} {in_path}; writing there would replace the input's own files. "
                                f"Choose a new or empty folder for {option}")
    if folder.exists() and not folder.is_dir():
        raise FolderRefused(f"{option} {folder}: is a file, not a folder; choose a new or empty folder for "
                            f"{option}")
    if folder.is_dir() and any(folder.iterdir()):
        found = folder_kind(folder)
        if found is None and not (legacy is not None and legacy(folder)):
            raise FolderRefused(f"{option} {folder}: {_contents(folder)}, with no {MARKER} marker; crt never "
                                f"writes into a folder it did not make. Choose a new or empty folder for {option}")
        if found is not None and found != kind:
            raise FolderRefused(f"{option} {folder}: is a {found} folder of crt, not a {kind} folder; choose a "
                                f"new or empty folder for {option}")
    folder.mkdir(parents=True, exist_ok=True)
    if folder_kind(folder) != kind:
        atomic_write_text(folder / MARKER, json.dumps({"kind": kind, "made_by": "crt"}) + "\n")
    return folder
